/* Sensor rules (see sma_sensors.h). */
#include "sma_sensors.h"

#include "sma_core.h"

uint8_t sma_mcp_known_id(uint8_t id_hi) { return id_hi == SMA_MCP_ID_9600 || id_hi == SMA_MCP_ID_9601; }

uint8_t sma_mcp_status_bits(uint8_t chip_id, uint8_t status) {
    uint8_t bits = 0;
    if (chip_id == SMA_MCP_ID_9601) {
        if (status & SMA_MCP_ST_BIT4)
            bits |= SMA_CH_TC_OPEN;
        if (status & SMA_MCP_ST_SHORT)
            bits |= SMA_CH_TC_SHORT;
    } else if (status & SMA_MCP_ST_BIT4) {
        bits |= SMA_CH_TC_RANGE; /* the MCP9600 cannot see an open input; it only says the EMF is out of range */
    }
    return bits;
}

uint8_t sma_mcp_config_ok(uint8_t sensor_cfg, uint8_t device_cfg) {
    return sensor_cfg == SMA_MCP_SENSOR_CFG && device_cfg == SMA_MCP_DEVICE_CFG;
}

void sma_hx_check_init(sma_hx_check *h) {
    h->flags = SMA_HX_SETTLING;
    h->started = 0;
    h->fast_count = 0;
    h->same_count = 0;
    h->last_raw = 0;
    h->first_ms = 0;
    h->last_ms = 0;
    h->interval_ms = 0;
}

uint8_t sma_hx_check_push(sma_hx_check *h, int32_t raw, uint32_t now_ms) {
    if (h->started && (uint32_t)(now_ms - h->last_ms) > SMA_HX_RESTART_MS)
        sma_hx_check_init(h); /* powered back up: it settles again */
    if (!h->started) {
        h->started = 1;
        h->first_ms = h->last_ms = now_ms;
        h->last_raw = raw;
        h->flags = SMA_HX_SETTLING;
        return 0; /* the first conversion after power-up is never settled */
    }
    uint32_t dt = now_ms - h->last_ms;
    h->last_ms = now_ms;
    if (dt < SMA_HX_MIN_INTERVAL_MS) {
        if (h->fast_count < 255)
            h->fast_count++;
    } else {
        h->fast_count = 0;
        /* Smoothed interval (1/4 weight), to tell a 10 Hz module from an 80 Hz one. */
        uint16_t d = dt > 1000 ? 1000 : (uint16_t)dt;
        h->interval_ms = h->interval_ms ? (uint16_t)((3u * h->interval_ms + d + 2) / 4) : d;
    }
    int at_rail = raw >= 8388607L || raw <= -8388608L; /* saturation is reported as such, not as stuck */
    if (raw == h->last_raw && !at_rail) {
        if (h->same_count < 255)
            h->same_count++;
    } else {
        h->same_count = 0;
    }
    h->last_raw = raw;
    uint8_t f = 0;
    if (h->fast_count >= SMA_HX_FAST_LIMIT)
        f |= SMA_HX_STUCK_LOW;
    if (h->same_count + 1 >= SMA_HX_SAME_LIMIT)
        f |= SMA_HX_STUCK_VALUE;
    if (h->interval_ms > 40)
        f |= SMA_HX_RATE_10HZ;
    uint16_t settle = (f & SMA_HX_RATE_10HZ) ? SMA_HX_SETTLE_10HZ_MS : SMA_HX_SETTLE_80HZ_MS;
    if ((uint32_t)(now_ms - h->first_ms) < settle || !h->interval_ms)
        f |= SMA_HX_SETTLING;
    h->flags = f;
    /* A quick one is not a conversion at all (DOUT low without a conversion), even before the limit is reached;
     * an exact zero count is what a line held low reads, so it is never used on its own (a real cell at exactly
     * zero only loses that one sample). */
    return !(f & (SMA_HX_STUCK_LOW | SMA_HX_STUCK_VALUE | SMA_HX_SETTLING)) && dt >= SMA_HX_MIN_INTERVAL_MS && raw != 0;
}
