/* smatui firmware core: command handling, telemetry and the protection logic, independent of the hardware.
 *
 * The sketch feeds it bytes from the serial port, sensor readings and the time (ms); it decides every wire's
 * duty. Nothing here touches a register, so the host tests run the very same code.
 */
#ifndef SMA_CORE_H
#define SMA_CORE_H

#include "sma_proto.h"
#include "sma_sensors.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SMA_FW_VERSION "smatui-fw 0.3.0"
#define SMA_MAX_WIRES 4

/* Per-wire status bits (same values as smatui.rig.base.ChannelStatus). */
#define SMA_CH_TC_OPEN 0x01
#define SMA_CH_TC_SHORT 0x02
#define SMA_CH_SENSOR_MISSING 0x04
#define SMA_CH_STALE 0x08
#define SMA_CH_OVERTEMP 0x10
#define SMA_CH_HEATER_DISABLED 0x20
#define SMA_CH_TC_RANGE 0x40 /* MCP9600 "input range": the EMF is outside the type's range */
#define SMA_CH_UNCOMMANDED 0x80 /* the wire heated with its duty at 0 (a MOSFET stuck on): latched */
/* Rig status bits (same values as smatui.rig.base.RigStatus). */
#define SMA_ST_FORCE_SATURATED 0x01
#define SMA_ST_FORCE_MISSING 0x02
#define SMA_ST_WATCHDOG_TRIPPED 0x04
#define SMA_ST_RESET_SEEN 0x10
#define SMA_ST_HEAT_EXPIRED 0x20 /* heaters were on and no SET_DUTY came within the watchdog time (latched) */
#define SMA_ST_FORCE_STUCK 0x40  /* HX711 data line stuck low, or the same count again and again */
#define SMA_ST_SUPPLY_OFF 0x80   /* the master-enable output is low: the heater supply is cut */

/* Bits in the HELLO "sensors found" byte. */
#define SMA_FOUND_HX711 0x80

/* Limits on what the host may configure (the firmware refuses anything outside). The cut-off and the link
 * watchdog have compile-time ceilings that SET_CONFIG can only stay under: a host (or a corrupt EEPROM) can make
 * the board stricter, never laxer than this build. */
#define SMA_TELEM_MIN_MS 20
#define SMA_TELEM_MAX_MS 1000
#define SMA_WATCHDOG_MIN_MS 100
#define SMA_WATCHDOG_MAX_MS 1000
#define SMA_CUTOFF_MAX_C16 (250 * 16)
#define SMA_STALE_MIN_MS 50
#define SMA_STALE_MAX_MS 5000
#define SMA_HX_MISSING_MS 500 /* no HX711 conversion for this long: force missing */

/* Uncommanded heating (a MOSFET stuck on, a shorted gate driver): a wire whose duty has been 0 for
 * SMA_UH_SETTLE_MS is watched; its reading may not rise more than SMA_UH_RISE_C16 over the lowest reading seen
 * since. The settle time covers the heat still on its way when the duty went to 0 (thermocouple lag and the
 * wires' input dead time, up to about 2.5 s on the lab's wires); 5 degC is far above the MCP9600's noise
 * (1/16 degC steps, a few tenths of noise) and far below what a wire at full power gains in a second
 * (tens of degC). The reference follows a warming room slowly (1/16 degC per SMA_UH_TRACK_MS, under
 * 0.5 degC a minute): heat from a switched-on wire comes within its time constant of 13-31 s, much faster. */
#define SMA_UH_SETTLE_MS 4000
#define SMA_UH_RISE_C16 (5 * 16)
#define SMA_UH_TRACK_MS 7500

/* CLEAR_FAULT's optional payload byte: which latches to release. */
#define SMA_CLEAR_TEMP_LATCHES 0x01 /* also over-temperature and uncommanded heat, on wires that have cooled */

/* Telemetry payload length for n wires: the v1 part (16 + 7n) and the v2 extension (6 + 2n). */
#define SMA_TELEM_LEN(n) (22 + 9 * (n))
/* Bounded work per loop pass: at most this many received bytes are decoded before PWM and sensors run again. */
#define SMA_RX_BYTES_PER_PASS 32
/* Transmit room kept free for telemetry shortly before it is due: answers (ACK, CONFIG, HELLO) are dropped rather
 * than let a flood of commands fill the UART buffer and block the loop. */
#define SMA_TX_TELEM_RESERVE (SMA_HEADER_LEN + 2 + SMA_TELEM_LEN(SMA_MAX_WIRES))
/* A full 128-byte transmit buffer drains in 11.1 ms at 115200 baud: further from the next telemetry than this,
 * an answer cannot be in its way. */
#define SMA_TX_DRAIN_MS 12

typedef struct {
    uint16_t telem_period_ms;
    uint16_t watchdog_ms;
    int16_t cutoff_c16;
    uint16_t stale_ms;
    uint8_t n_wires;
    int32_t hx_tare;          /* counts */
    float hx_scale_n;         /* newtons per count */
} sma_config;

typedef void (*sma_tx_fn)(const uint8_t *frame, uint8_t len, void *ctx);

typedef struct {
    sma_config cfg;
    uint8_t cfg_dirty;        /* set when the host changed cfg: the sketch saves it to EEPROM */
    sma_decoder dec;
    sma_tx_fn tx;
    void *tx_ctx;
    uint8_t tx_seq;
    uint8_t reset_flags;      /* MCUSR at boot, reported in HELLO */
    uint8_t sensors_found;    /* bit i: MCP9600 of wire i answered at boot; SMA_FOUND_HX711 */

    uint16_t req_duty[SMA_MAX_WIRES];     /* what the host asked for */
    uint16_t applied_duty[SMA_MAX_WIRES]; /* what the protection allows: drive the PWM with this */
    uint8_t ch_status[SMA_MAX_WIRES];

    int16_t temp_c16[SMA_MAX_WIRES];
    uint32_t temp_t_ms[SMA_MAX_WIRES];
    uint8_t have_temp[SMA_MAX_WIRES];
    uint8_t sensor_bits[SMA_MAX_WIRES];   /* TC_OPEN / TC_SHORT / SENSOR_MISSING from the driver */
    uint8_t overtemp_latched[SMA_MAX_WIRES];
    uint8_t uncommanded_latched[SMA_MAX_WIRES];
    uint8_t quiet_armed[SMA_MAX_WIRES];   /* duty 0 long enough: the uncommanded-heat watch is on */
    int16_t quiet_ref_c16[SMA_MAX_WIRES]; /* lowest reading since (rising slowly with the room) */
    uint32_t quiet_since_ms[SMA_MAX_WIRES]; /* applied duty 0 since; or the reference's last rise when armed */
    uint8_t chip_id[SMA_MAX_WIRES];       /* 0 none, SMA_MCP_ID_9600 or SMA_MCP_ID_9601 (set by the sketch) */
    uint8_t chip_resets[SMA_MAX_WIRES];   /* times the chip was found reset and re-configured (wraps) */
    uint8_t i2c_recoveries;               /* bus recoveries since boot (wraps) */
    uint16_t tx_dropped;                  /* answers dropped to keep room for telemetry (wraps) */

    int32_t hx_raw;
    uint32_t hx_t_ms;
    uint8_t have_hx;
    sma_hx_check hx_check;

    uint32_t last_cmd_ms;   /* any valid command: keeps the link */
    uint32_t last_heat_ms;  /* a fresh SET_DUTY only: the permission to heat */
    uint8_t last_duty_seq;  /* SEQ of the last SET_DUTY taken: a replayed or older frame renews nothing */
    uint8_t have_duty_seq;  /* 0 after boot and CLEAR_FAULT: the next SET_DUTY may carry any SEQ */
    uint8_t master_enable;  /* drive the heater supply's series switch with this (1 = supply on) */
    uint8_t wd_tripped;
    uint8_t heat_expired;
    uint8_t reset_seen;
    uint32_t next_telem_ms;
    uint16_t rx_frames;
    uint8_t status;
} sma_core;

void sma_config_defaults(sma_config *cfg);
/* 1 when every field is inside the limits above (used for configs read back from EEPROM). */
int sma_config_valid(const sma_config *cfg);

/* cfg: settings kept from EEPROM, or NULL for the defaults. Every duty starts at 0. */
void sma_core_init(sma_core *c, const sma_config *cfg, uint32_t now_ms, sma_tx_fn tx, void *tx_ctx);
/* Unsolicited HELLO, sent once at boot. */
void sma_core_send_hello(sma_core *c);
/* One received byte; handles any command it completes. */
void sma_core_rx_byte(sma_core *c, uint8_t b, uint32_t now_ms);
/* A thermocouple reading: sensor_bits from the driver; fresh=1 when temp_c16 is a new conversion. */
void sma_core_set_temp(sma_core *c, uint8_t wire, uint8_t sensor_bits, uint8_t fresh, int16_t temp_c16, uint32_t now_ms);
/* A conversion read from the HX711 (signed 24-bit count); stuck-low, stuck and unsettled readings are not used. */
void sma_core_set_force_raw(sma_core *c, int32_t raw, uint32_t now_ms);
/* 1 when a frame of this type and length may be written now without blocking, with room bytes free in the
 * transmit buffer and the next telemetry due in ms_to_telemetry. */
uint8_t sma_tx_admit(uint8_t type, uint8_t len, uint16_t room, uint32_t ms_to_telemetry);
/* Milliseconds until the next telemetry frame is due (0 when it is due now). */
uint32_t sma_core_ms_to_telemetry(const sma_core *c, uint32_t now_ms);
/* Runs the protection and, when due, sends telemetry. Call at least every few ms; then apply applied_duty. */
void sma_core_update(sma_core *c, uint32_t now_ms);
/* Protection only (no telemetry): the watchdog, cut-off and sensor checks that decide applied_duty. */
void sma_core_protect(sma_core *c, uint32_t now_ms);
/* Force in mN from the last conversion with the stored tare and scale. */
int32_t sma_core_force_mn(const sma_core *c);
/* Telemetry payload for now_ms into out (>= SMA_TELEM_LEN(SMA_MAX_WIRES) bytes); returns its length. */
uint8_t sma_core_telemetry_payload(const sma_core *c, uint32_t now_ms, uint8_t *out);

#ifdef __cplusplus
}
#endif
#endif
