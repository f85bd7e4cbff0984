/* Sensor rules of the smatui firmware: how to read the MCP9600/MCP9601 status and configuration, and how to tell a
 * working HX711 from one whose data line is stuck. Plain C without registers, so the host tests run it. */
#ifndef SMA_SENSORS_H
#define SMA_SENSORS_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---- MCP9600 / MCP9601 thermocouple amplifiers ---- */
#define SMA_MCP_REG_HOT 0x00
#define SMA_MCP_REG_STATUS 0x04
#define SMA_MCP_REG_SENSOR_CFG 0x05
#define SMA_MCP_REG_DEVICE_CFG 0x06
#define SMA_MCP_REG_DEVICE_ID 0x20
#define SMA_MCP_ID_9600 0x40 /* high byte of the device ID register */
#define SMA_MCP_ID_9601 0x41 /* the variant with open/short detection */
#define SMA_MCP_ST_UPDATE 0x40   /* hot-junction register updated; the host clears it by writing 0 */
#define SMA_MCP_ST_SHORT 0x20    /* MCP9601 only: thermocouple shorted (unimplemented on the MCP9600) */
#define SMA_MCP_ST_BIT4 0x10     /* MCP9601: open circuit; MCP9600: input range (EMF outside the type's range) */
/* What the firmware writes: type K, no filter; 16-bit ADC (~80 ms per conversion), cold junction 0.0625 degC.
 * A chip reset (brown-out) reads back 0x00 in the device config: 18-bit, 320 ms conversions. */
#define SMA_MCP_SENSOR_CFG 0x00
#define SMA_MCP_DEVICE_CFG 0x20

/* 1 when the device ID's high byte is an MCP9600 or MCP9601. */
uint8_t sma_mcp_known_id(uint8_t id_hi);
/* Channel status bits (SMA_CH_TC_OPEN / SMA_CH_TC_SHORT / SMA_CH_TC_RANGE) a status register value means on that
 * chip: bit 4 is open circuit only on the MCP9601, input range on the MCP9600; bit 5 means short only on the MCP9601. */
uint8_t sma_mcp_status_bits(uint8_t chip_id, uint8_t status);
/* 1 when both configuration registers still hold what the firmware wrote (0 after a silent reset). */
uint8_t sma_mcp_config_ok(uint8_t sensor_cfg, uint8_t device_cfg);

/* ---- HX711 load-cell ADC ---- */
#define SMA_HX_STUCK_LOW 0x01   /* DOUT never goes high: every poll "finds" a conversion (dead chip, short) */
#define SMA_HX_STUCK_VALUE 0x02 /* the same count again and again: a real 24-bit ADC always has noise */
#define SMA_HX_SETTLING 0x04    /* just (re)started: the first conversions are not settled yet */
#define SMA_HX_RATE_10HZ 0x08   /* the module runs at 10 samples/s (RATE pin low), else 80 */

#define SMA_HX_MIN_INTERVAL_MS 6 /* 80 Hz gives 12.5 ms between conversions; quicker ones are a DOUT held low */
#define SMA_HX_FAST_LIMIT 3      /* that many quick ones in a row: stuck low */
#define SMA_HX_SAME_LIMIT 12     /* that many identical counts in a row: stuck value */
#define SMA_HX_RESTART_MS 500    /* no conversion for this long: the chip restarted, settle again */
#define SMA_HX_SETTLE_10HZ_MS 400 /* datasheet settling time at 10 Hz ... */
#define SMA_HX_SETTLE_80HZ_MS 50  /* ... and at 80 Hz */

typedef struct {
    uint8_t flags;
    uint8_t started;      /* a first conversion was seen since (re)start */
    uint8_t fast_count;
    uint8_t same_count;
    int32_t last_raw;
    uint32_t first_ms;    /* time of the first conversion after (re)start */
    uint32_t last_ms;     /* time of the last conversion of any kind */
    uint16_t interval_ms; /* smoothed interval between conversions */
} sma_hx_check;

void sma_hx_check_init(sma_hx_check *h);
/* One conversion read from the chip at now_ms; returns 1 when it may be used as a force reading. */
uint8_t sma_hx_check_push(sma_hx_check *h, int32_t raw, uint32_t now_ms);

#ifdef __cplusplus
}
#endif
#endif
