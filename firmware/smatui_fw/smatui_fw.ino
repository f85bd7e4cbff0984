// smatui firmware for the Arduino Mega 2560: PWM heaters, MCP9600 thermocouples, HX711 load cell.
//
// This file is only the glue to the hardware. The protocol, the link watchdog, the over-temperature cut-off and
// the sensor-fault rules live in core/ (plain C, unit-tested on the host): this sketch feeds that core with
// bytes, readings and millis(), and drives each PWM with the duty the core allows.
//
// Pins: wire 0..3 heaters on D2 (OC3B), D3 (OC3C), D7 (OC4B), D8 (OC4C), 1 kHz PWM;
//       MCP9600 or MCP9601 of wire i at I2C address 0x60+i (SDA D20 = PD1, SCL D21 = PD0); HX711 DOUT D22 (PA0),
//       SCK D23 (PA1);
//       D13 (PB7) is high while the main loop works (a scope, or the emulator, measures the loop time with it);
//       D9 (PH6) is the master enable: high only while heating is allowed. Wire it to a relay or a second MOSFET
//       in series with the heater supply (firmware/README.md): it drops on uncommanded heat, the cut-off, the
//       watchdog and after every reset, so a wire whose own MOSFET failed short still loses its supply.
#include <Arduino.h>
#include <Wire.h>
#include <avr/eeprom.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "sma_core.h"

#define PWM_TOP 1999u          // 16 MHz / 8 / 2000 = 1 kHz
#define MCP_BASE_ADDR 0x60
#define MCP_POLL_MS 20         // the 16-bit ADC converts every ~80 ms: each 0.2 s period sees fresh readings
#define MCP_REPROBE_MS 1000
#define MCP_RECHECK_MS 250     // one chip's configuration is read back every 250 ms: each chip once a second
#define I2C_TIMEOUT_US 3000
#define EE_MAGIC 0x5A31

// ---- every heater off before anything else runs ----------------------------------------------------------------
uint8_t mcusr_at_boot __attribute__((section(".noinit")));

void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void) {
    mcusr_at_boot = MCUSR;
    MCUSR = 0;
    wdt_disable();  // a watchdog reset leaves it running at 15 ms: stop it for the core's start-up; setup() re-arms it
    PORTE &= ~(_BV(PE4) | _BV(PE5));
    DDRE |= _BV(PE4) | _BV(PE5);
    PORTH &= ~(_BV(PH4) | _BV(PH5) | _BV(PH6));  // PH6: the master enable, supply off
    DDRH |= _BV(PH4) | _BV(PH5) | _BV(PH6);
}

static void master_enable_write(uint8_t on) {
    if (on)
        PORTH |= _BV(PH6);
    else
        PORTH &= ~_BV(PH6);
}

// ---- PWM -----------------------------------------------------------------------------------------------------
struct PwmOut {
    volatile uint8_t *tccra;
    uint8_t com;
    volatile uint16_t *ocr;
    volatile uint8_t *port;
    uint8_t bit;
};

static const PwmOut PWM[SMA_MAX_WIRES] = {
    {&TCCR3A, _BV(COM3B1), &OCR3B, &PORTE, _BV(PE4)},  // D2
    {&TCCR3A, _BV(COM3C1), &OCR3C, &PORTE, _BV(PE5)},  // D3
    {&TCCR4A, _BV(COM4B1), &OCR4B, &PORTH, _BV(PH4)},  // D7
    {&TCCR4A, _BV(COM4C1), &OCR4C, &PORTH, _BV(PH5)},  // D8
};
static uint16_t pwm_last[SMA_MAX_WIRES];

static void pwm_setup() {
    // Fast PWM with TOP = OCRnA (mode 15), prescaler 8; channels B and C drive the heaters and start disconnected.
    // (Mode 15 rather than ICRn as TOP: same output on the board, and simavr 1.6 emulates it efficiently.)
    TCCR3A = _BV(WGM31) | _BV(WGM30);
    TCCR3B = _BV(WGM33) | _BV(WGM32) | _BV(CS31);
    OCR3A = PWM_TOP;
    TCCR4A = _BV(WGM41) | _BV(WGM40);
    TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS41);
    OCR4A = PWM_TOP;
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) pwm_last[w] = 0;
}

static void pwm_write(uint8_t w, uint16_t duty) {
    if (duty == pwm_last[w]) return;
    pwm_last[w] = duty;
    const PwmOut &p = PWM[w];
    uint32_t counts = ((uint32_t)duty * (PWM_TOP + 1) + SMA_DUTY_FULL / 2) / SMA_DUTY_FULL;
    uint8_t sreg = SREG;
    cli();
    if (counts == 0) {  // disconnect: OCR=0 would still give a one-count spike
        *p.tccra &= ~p.com;
        *p.port &= ~p.bit;
    } else if (counts > PWM_TOP) {
        *p.tccra &= ~p.com;
        *p.port |= p.bit;
    } else {
        *p.ocr = (uint16_t)(counts - 1);
        *p.tccra |= p.com;
    }
    SREG = sreg;
}

// ---- I2C bus recovery ------------------------------------------------------------------------------------------
// A slave reset in the middle of a read (every host connect resets the Mega mid-poll) can hold SDA low forever.
// Clocking SCL until it lets go (at most 9 pulses: the rest of its byte and the ACK) and sending a STOP frees it.
static sma_core core;

static uint8_t i2c_sda_low() { return !(PIND & _BV(PD1)); }

static void i2c_begin() {
    Wire.begin();
    Wire.setClock(100000);
    Wire.setWireTimeout(I2C_TIMEOUT_US, true);  // a stuck bus must not hang the loop
}

static void i2c_recover(uint8_t counted) {
    TWCR = 0;  // the TWI lets go of the pins: plain I/O from here
    DDRD &= ~(_BV(PD0) | _BV(PD1));
    PORTD |= _BV(PD0) | _BV(PD1);
    delayMicroseconds(5);
    for (uint8_t i = 0; i < 9 && i2c_sda_low(); i++) {
        PORTD &= ~_BV(PD0);  // open drain: drive SCL low ...
        DDRD |= _BV(PD0);
        delayMicroseconds(5);
        DDRD &= ~_BV(PD0);  // ... and release it (pull-up)
        PORTD |= _BV(PD0);
        delayMicroseconds(5);
    }
    PORTD &= ~_BV(PD1);  // STOP: SDA low -> high while SCL is high
    DDRD |= _BV(PD1);
    delayMicroseconds(5);
    DDRD &= ~_BV(PD1);
    PORTD |= _BV(PD1);
    delayMicroseconds(5);
    i2c_begin();
    if (counted) core.i2c_recoveries++;
}

// ---- MCP9600 / MCP9601 ---------------------------------------------------------------------------------------
static uint8_t mcp_present[SMA_MAX_WIRES];
static uint32_t mcp_last_probe, mcp_last_recheck;
static uint8_t mcp_recheck_next;

static int8_t mcp_read(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n) {
    Wire.beginTransmission(addr);
    Wire.write(reg);
    if (Wire.endTransmission(false) != 0) return -1;
    if (Wire.requestFrom(addr, n) != n) return -1;
    for (uint8_t i = 0; i < n; i++) buf[i] = Wire.read();
    return 0;
}

static int8_t mcp_write(uint8_t addr, uint8_t reg, uint8_t v) {
    Wire.beginTransmission(addr);
    Wire.write(reg);
    Wire.write(v);
    return Wire.endTransmission() == 0 ? 0 : -1;
}

static int8_t mcp_configure(uint8_t addr) {
    if (mcp_write(addr, SMA_MCP_REG_SENSOR_CFG, SMA_MCP_SENSOR_CFG) != 0) return -1;
    return mcp_write(addr, SMA_MCP_REG_DEVICE_CFG, SMA_MCP_DEVICE_CFG);
}

// Which chip answers for wire w (0 none, SMA_MCP_ID_9600, SMA_MCP_ID_9601), configured.
static uint8_t mcp_probe(uint8_t w) {
    uint8_t id[2];
    uint8_t addr = MCP_BASE_ADDR + w;
    if (mcp_read(addr, SMA_MCP_REG_DEVICE_ID, id, 2) != 0 || !sma_mcp_known_id(id[0])) return 0;
    if (mcp_configure(addr) != 0) return 0;
    return id[0];
}

static void mcp_lost(uint8_t w, uint32_t now) {
    mcp_present[w] = 0;
    core.chip_id[w] = 0;
    core.sensors_found &= ~(1 << w);
    sma_core_set_temp(&core, w, SMA_CH_SENSOR_MISSING, 0, 0, now);
}

// A brown-out or glitch resets a chip silently to 18-bit conversions (320 ms): read the configuration back and
// write it again when it differs.
static void mcp_recheck(uint8_t w, uint32_t now) {
    uint8_t addr = MCP_BASE_ADDR + w;
    uint8_t cfg[2];
    if (mcp_read(addr, SMA_MCP_REG_SENSOR_CFG, cfg, 1) != 0 || mcp_read(addr, SMA_MCP_REG_DEVICE_CFG, cfg + 1, 1) != 0) {
        mcp_lost(w, now);
        return;
    }
    if (!sma_mcp_config_ok(cfg[0], cfg[1])) {
        core.chip_resets[w]++;
        if (mcp_configure(addr) != 0) mcp_lost(w, now);
    }
}

static void mcp_poll(sma_core *c, uint32_t now) {
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) {
        uint8_t addr = MCP_BASE_ADDR + w;
        if (!mcp_present[w]) {
            sma_core_set_temp(c, w, SMA_CH_SENSOR_MISSING, 0, 0, now);
            continue;
        }
        uint8_t st, t[2];
        if (mcp_read(addr, SMA_MCP_REG_STATUS, &st, 1) != 0) {
            mcp_lost(w, now);
            continue;
        }
        uint8_t bits = sma_mcp_status_bits(c->chip_id[w], st);
        uint8_t fresh = 0;
        int16_t temp = 0;
        if (st & SMA_MCP_ST_UPDATE) {
            // Clear the flag first, then read: a conversion that lands in between sets the flag again and is read
            // next time. (Reading first and clearing after would throw such a conversion away.)
            mcp_write(addr, SMA_MCP_REG_STATUS, st & ~SMA_MCP_ST_UPDATE);
            if (mcp_read(addr, SMA_MCP_REG_HOT, t, 2) == 0) {
                temp = (int16_t)(((uint16_t)t[0] << 8) | t[1]);  // already 1/16 degC
                fresh = 1;
            }
        }
        sma_core_set_temp(c, w, bits, fresh, temp, now);
    }
    if (now - mcp_last_recheck >= MCP_RECHECK_MS) {
        mcp_last_recheck = now;
        uint8_t w = mcp_recheck_next;
        mcp_recheck_next = (uint8_t)((w + 1) % SMA_MAX_WIRES);
        if (mcp_present[w]) mcp_recheck(w, now);
    }
    if (now - mcp_last_probe >= MCP_REPROBE_MS) {  // a sensor plugged back in comes back by itself
        mcp_last_probe = now;
        for (uint8_t w = 0; w < SMA_MAX_WIRES; w++)
            if (!mcp_present[w]) {
                uint8_t id = mcp_probe(w);
                if (id) {
                    mcp_present[w] = 1;
                    c->chip_id[w] = id;
                    c->sensors_found |= 1 << w;
                }
            }
    }
}

// ---- HX711 ---------------------------------------------------------------------------------------------------
static void hx_setup() {
    DDRA &= ~_BV(PA0);
    PORTA |= _BV(PA0);  // pull-up: an absent HX711 reads "not ready"
    DDRA |= _BV(PA1);
    PORTA &= ~_BV(PA1);
}

static void hx_poll(sma_core *c, uint32_t now) {
    if (PINA & _BV(PA0)) return;  // DOUT high: no new conversion
    uint32_t v = 0;
    uint8_t sreg = SREG;
    cli();  // SCK high for more than 60 us would power the HX711 down
    for (uint8_t i = 0; i < 24; i++) {
        PORTA |= _BV(PA1);
        delayMicroseconds(1);
        v = (v << 1) | (PINA & _BV(PA0) ? 1 : 0);
        PORTA &= ~_BV(PA1);
        delayMicroseconds(1);
    }
    PORTA |= _BV(PA1);  // 25th pulse: channel A, gain 128 for the next conversion
    delayMicroseconds(1);
    PORTA &= ~_BV(PA1);
    SREG = sreg;
    int32_t raw = (v & 0x800000UL) ? (int32_t)(v | 0xFF000000UL) : (int32_t)v;
    c->sensors_found |= SMA_FOUND_HX711;
    sma_core_set_force_raw(c, raw, now);
}

// ---- EEPROM --------------------------------------------------------------------------------------------------
struct EeConfig {
    uint16_t magic;
    sma_config cfg;
    uint16_t crc;
};

static uint8_t ee_load(sma_config *cfg) {
    EeConfig e;
    eeprom_read_block(&e, (const void *)0, sizeof e);
    if (e.magic != EE_MAGIC || sma_crc16(0xFFFF, (const uint8_t *)&e.cfg, sizeof e.cfg) != e.crc) return 0;
    *cfg = e.cfg;
    return 1;
}

static void ee_save(const sma_config *cfg) {
    EeConfig e;
    e.magic = EE_MAGIC;
    e.cfg = *cfg;
    e.crc = sma_crc16(0xFFFF, (const uint8_t *)&e.cfg, sizeof e.cfg);
    eeprom_update_block(&e, (void *)0, sizeof e);  // only changed bytes are written: no wear on reconnects
}

// ---- main ----------------------------------------------------------------------------------------------------
static uint32_t mcp_next_ms;

// Never block on a full transmit buffer: answers give way so telemetry always fits (a command flood would
// otherwise stall the loop until the hardware watchdog resets the board).
static void serial_tx(const uint8_t *frame, uint8_t len, void *) {
    uint32_t ms_to_telem = sma_core_ms_to_telemetry(&core, millis());
    if (!sma_tx_admit(frame[2], len, (uint16_t)Serial.availableForWrite(), ms_to_telem)) {
        core.tx_dropped++;
        return;
    }
    Serial.write(frame, len);
}

void setup() {
    pwm_setup();
    // The watchdog is armed before anything that talks to a sensor: a bus that hangs during set-up resets the
    // board (every PWM and the master enable low) instead of leaving it stuck.
    wdt_enable(WDTO_250MS);
    DDRB |= _BV(PB7);  // busy pin
    PORTB |= _BV(PB7);
    hx_setup();
    Serial.begin(115200);
    sma_config cfg;
    uint8_t have = ee_load(&cfg);
    sma_core_init(&core, have ? &cfg : NULL, millis(), serial_tx, NULL);
    core.reset_flags = mcusr_at_boot;  // 0 on a real Mega: its bootloader clears MCUSR (firmware/README.md)
    DDRD &= ~(_BV(PD0) | _BV(PD1));
    PORTD |= _BV(PD0) | _BV(PD1);
    delayMicroseconds(10);
    wdt_reset();
    i2c_recover(i2c_sda_low());  // always free the bus at boot; counted only when a slave was holding SDA
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) {
        wdt_reset();  // each probe is bounded by the I2C timeout (a few ms)
        core.chip_id[w] = mcp_probe(w);
        mcp_present[w] = core.chip_id[w] != 0;
        if (mcp_present[w]) core.sensors_found |= 1 << w;
    }
    mcp_last_probe = mcp_last_recheck = millis();
    mcp_next_ms = millis();
    sma_core_send_hello(&core);
    wdt_reset();
}

void loop() {
    PORTB |= _BV(PB7);
    wdt_reset();
    uint32_t now = millis();
    // Bounded work per pass: a flood of valid frames waits in the UART buffer (or overruns it) instead of
    // starving the PWM, the sensors and the watchdog reset below.
    for (uint8_t k = 0; k < SMA_RX_BYTES_PER_PASS && Serial.available() > 0; k++)
        sma_core_rx_byte(&core, (uint8_t)Serial.read(), now);
    if ((int32_t)(now - mcp_next_ms) >= 0) {
        // A bus timeout, or SDA held low while the bus is idle: clock the stuck slave free first.
        if (Wire.getWireTimeoutFlag() || i2c_sda_low()) {
            Wire.clearWireTimeoutFlag();
            i2c_recover(1);
        }
        mcp_poll(&core, now);
        mcp_next_ms += MCP_POLL_MS;
        if ((int32_t)(now - mcp_next_ms) >= 0) mcp_next_ms = now + MCP_POLL_MS;
    }
    hx_poll(&core, now);
    sma_core_update(&core, now);
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) pwm_write(w, core.applied_duty[w]);
    master_enable_write(core.master_enable);
    if (core.cfg_dirty) {
        core.cfg_dirty = 0;
        ee_save(&core.cfg);
    }
    PORTB &= ~_BV(PB7);
    // Idle until the next interrupt (the 1 ms timer tick or a received byte).
    set_sleep_mode(SLEEP_MODE_IDLE);
    sleep_enable();
    sleep_cpu();
    sleep_disable();
}
