/* smatui firmware core (see sma_core.h): commands, telemetry and the protection that keeps wires safe on its own. */
#include "sma_core.h"

#include <string.h>

void sma_config_defaults(sma_config *cfg) {
    cfg->telem_period_ms = 100; /* a 200 ms host period always finds a fresh frame */
    cfg->watchdog_ms = 500;
    cfg->cutoff_c16 = 250 * 16;
    cfg->stale_ms = 500;
    cfg->n_wires = SMA_MAX_WIRES;
    cfg->hx_tare = 0;
    cfg->hx_scale_n = 5e-5f; /* a typical 5 kg cell on an HX711 at gain 128; the host calibrates it */
}

static int scale_ok(float s) { return s == s && s > -1e3f && s < 1e3f && s != 0.0f; }

int sma_config_valid(const sma_config *cfg) {
    return cfg->telem_period_ms >= SMA_TELEM_MIN_MS && cfg->telem_period_ms <= SMA_TELEM_MAX_MS &&
           cfg->watchdog_ms >= SMA_WATCHDOG_MIN_MS && cfg->watchdog_ms <= SMA_WATCHDOG_MAX_MS &&
           cfg->cutoff_c16 >= 0 && cfg->cutoff_c16 <= SMA_CUTOFF_MAX_C16 && cfg->stale_ms >= SMA_STALE_MIN_MS &&
           cfg->stale_ms <= SMA_STALE_MAX_MS && cfg->n_wires >= 1 && cfg->n_wires <= SMA_MAX_WIRES &&
           scale_ok(cfg->hx_scale_n);
}

void sma_core_init(sma_core *c, const sma_config *cfg, uint32_t now_ms, sma_tx_fn tx, void *tx_ctx) {
    memset(c, 0, sizeof(*c));
    if (cfg && sma_config_valid(cfg))
        c->cfg = *cfg;
    else
        sma_config_defaults(&c->cfg);
    sma_decoder_init(&c->dec);
    c->tx = tx;
    c->tx_ctx = tx_ctx;
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) {
        c->temp_c16[w] = SMA_TEMP_INVALID;
        c->quiet_since_ms[w] = now_ms; /* every heater is off from reset: the watch arms after the settle time */
    }
    c->last_cmd_ms = now_ms;
    c->last_heat_ms = now_ms;
    sma_hx_check_init(&c->hx_check);
    c->reset_seen = 1; /* until a host clears faults: tells it the board has (re)booted */
    c->next_telem_ms = now_ms + c->cfg.telem_period_ms;
    sma_core_protect(c, now_ms);
}

static void send(sma_core *c, uint8_t type, const uint8_t *payload, uint8_t len) {
    uint8_t frame[SMA_MAX_FRAME];
    uint8_t n = sma_encode(type, c->tx_seq, payload, len, frame);
    if (n && c->tx) {
        c->tx_seq++;
        c->tx(frame, n, c->tx_ctx);
    }
}

void sma_core_send_hello(sma_core *c) {
    uint8_t p[5 + sizeof(SMA_FW_VERSION)];
    p[0] = SMA_PROTO_VERSION;
    p[1] = c->cfg.n_wires;
    p[2] = SMA_MAX_WIRES;
    p[3] = c->sensors_found;
    p[4] = c->reset_flags;
    memcpy(p + 5, SMA_FW_VERSION, sizeof(SMA_FW_VERSION) - 1);
    send(c, SMA_T_HELLO, p, (uint8_t)(5 + sizeof(SMA_FW_VERSION) - 1));
}

static void send_ack(sma_core *c, const sma_frame *f, uint8_t result) {
    uint8_t p[3] = {f->type, f->seq, result};
    send(c, SMA_T_ACK, p, 3);
}

static void send_config(sma_core *c) {
    uint8_t p[17];
    uint32_t bits;
    sma_put_u16(p, c->cfg.telem_period_ms);
    sma_put_u16(p + 2, c->cfg.watchdog_ms);
    sma_put_u16(p + 4, (uint16_t)c->cfg.cutoff_c16);
    sma_put_u16(p + 6, c->cfg.stale_ms);
    p[8] = c->cfg.n_wires;
    sma_put_u32(p + 9, (uint32_t)c->cfg.hx_tare);
    memcpy(&bits, &c->cfg.hx_scale_n, 4);
    sma_put_u32(p + 13, bits);
    send(c, SMA_T_CONFIG, p, 17);
}

static uint8_t set_config(sma_core *c, uint8_t param, int32_t v, uint32_t now_ms) {
    sma_config n = c->cfg;
    switch (param) {
    case SMA_P_TELEM_PERIOD_MS: n.telem_period_ms = (uint16_t)v; break;
    case SMA_P_WATCHDOG_MS: n.watchdog_ms = (uint16_t)v; break;
    case SMA_P_CUTOFF_C16: n.cutoff_c16 = (int16_t)v; break;
    case SMA_P_STALE_MS: n.stale_ms = (uint16_t)v; break;
    case SMA_P_N_WIRES: n.n_wires = (uint8_t)v; break;
    case SMA_P_HX_TARE:
        if (v < -8388608L || v > 8388607L)
            return SMA_R_BAD_VALUE;
        n.hx_tare = v;
        break;
    case SMA_P_HX_SCALE: memcpy(&n.hx_scale_n, &v, 4); break;
    default: return SMA_R_UNKNOWN_PARAM;
    }
    /* Range check on the raw value too: a truncating cast must not turn 70000 ms into a valid 4464 ms. */
    if (param <= SMA_P_N_WIRES && (v < 0 || v > 0x7FFF))
        return SMA_R_BAD_VALUE;
    if (!sma_config_valid(&n))
        return SMA_R_BAD_VALUE;
    c->cfg = n;
    c->cfg_dirty = 1;
    if (param == SMA_P_TELEM_PERIOD_MS)
        c->next_telem_ms = now_ms + n.telem_period_ms;
    return SMA_R_OK;
}

/* A wire whose latch may be released: below the cut-off, and (after uncommanded heat) back within half the rise
 * bound of the reading it had before it heated by itself. */
static uint8_t wire_cooled(const sma_core *c, uint8_t w) {
    if (!c->have_temp[w] || c->sensor_bits[w])
        return 0;
    if (c->temp_c16[w] >= c->cfg.cutoff_c16)
        return 0;
    return !c->uncommanded_latched[w] || c->temp_c16[w] <= c->quiet_ref_c16[w] + SMA_UH_RISE_C16 / 2;
}

/* CLEAR_FAULT: the link watchdog, an expired heat permission and the reboot flag; with SMA_CLEAR_TEMP_LATCHES
 * also the over-temperature and uncommanded-heat latches of wires that have cooled (the host sends that only on
 * the operator's word). It renews no permission to heat and drops every request: nothing heats again before a
 * fresh SET_DUTY, and that SET_DUTY may start a new SEQ count (a host that reconnected). */
static void clear_faults(sma_core *c, uint8_t flags, uint32_t now_ms) {
    c->wd_tripped = 0;
    c->heat_expired = 0;
    c->reset_seen = 0;
    c->last_cmd_ms = now_ms;
    c->have_duty_seq = 0;
    memset(c->req_duty, 0, sizeof(c->req_duty));
    if (!(flags & SMA_CLEAR_TEMP_LATCHES))
        return;
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) {
        if (!wire_cooled(c, w))
            continue;
        c->overtemp_latched[w] = 0;
        if (c->uncommanded_latched[w]) {
            c->uncommanded_latched[w] = 0;
            c->quiet_armed[w] = 0;
            c->quiet_since_ms[w] = now_ms;
        }
    }
}

/* A SET_DUTY whose SEQ is not ahead of the last one taken (the same frame again, or an older one) is a replay. */
static uint8_t duty_seq_fresh(const sma_core *c, uint8_t seq) {
    uint8_t ahead = (uint8_t)(seq - c->last_duty_seq);
    return !c->have_duty_seq || (ahead != 0 && ahead < 128);
}

static void handle(sma_core *c, const sma_frame *f, uint32_t now_ms) {
    uint8_t r = SMA_R_OK;
    c->rx_frames++;
    switch (f->type) {
    case SMA_T_HELLO_REQ:
    case SMA_T_GET_CONFIG:
    case SMA_T_PING:
        if (f->len != 0) {
            r = SMA_R_BAD_LENGTH; /* answered with an ACK, not a HELLO or CONFIG: the host sees the refusal */
            break;
        }
        if (f->type == SMA_T_PING)
            break;
        c->last_cmd_ms = now_ms;
        if (f->type == SMA_T_HELLO_REQ)
            sma_core_send_hello(c);
        else
            send_config(c);
        return;
    case SMA_T_SET_DUTY: {
        uint8_t n = f->len ? f->payload[0] : 0xFF;
        if (f->len == 0 || n > SMA_MAX_WIRES || f->len != 1 + 2 * n) {
            r = SMA_R_BAD_LENGTH;
            break;
        }
        uint16_t d[SMA_MAX_WIRES] = {0};
        for (uint8_t w = 0; w < n; w++) {
            d[w] = sma_get_u16(f->payload + 1 + 2 * w);
            if (d[w] > SMA_DUTY_FULL)
                r = SMA_R_BAD_VALUE;
        }
        if (r != SMA_R_OK)
            break;
        if (!duty_seq_fresh(c, f->seq)) {
            r = SMA_R_OLD_SEQ; /* a replayed frame neither heats nor renews anything, nor feeds the watchdog */
            break;
        }
        c->last_duty_seq = f->seq;
        c->have_duty_seq = 1;
        /* After a watchdog trip or a reset nothing heats until the host has cleared the fault and asks again. */
        if (c->wd_tripped || c->reset_seen)
            break;
        memcpy(c->req_duty, d, sizeof(d));
        c->last_heat_ms = now_ms; /* only the control loop's own, fresh duty command renews the permission to heat */
        break;
    }
    case SMA_T_SET_CONFIG:
        if (f->len != 5) {
            r = SMA_R_BAD_LENGTH;
            break;
        }
        r = set_config(c, f->payload[0], (int32_t)sma_get_u32(f->payload + 1), now_ms);
        break;
    case SMA_T_CLEAR_FAULT:
        if (f->len > 1) {
            r = SMA_R_BAD_LENGTH;
            break;
        }
        if (f->len == 1 && (f->payload[0] & ~SMA_CLEAR_TEMP_LATCHES)) {
            r = SMA_R_BAD_VALUE;
            break;
        }
        clear_faults(c, f->len ? f->payload[0] : 0, now_ms);
        break;
    default: r = SMA_R_UNKNOWN_TYPE; break;
    }
    if (r == SMA_R_OK)
        c->last_cmd_ms = now_ms; /* only a valid command feeds the link watchdog */
    send_ack(c, f, r);
    sma_core_protect(c, now_ms);
}

void sma_core_rx_byte(sma_core *c, uint8_t b, uint32_t now_ms) {
    sma_frame f;
    if (sma_decoder_push(&c->dec, b, &f)) {
        do {
            handle(c, &f, now_ms);
        } while (sma_decoder_next(&c->dec, &f));
    }
}

void sma_core_set_temp(sma_core *c, uint8_t wire, uint8_t sensor_bits, uint8_t fresh, int16_t temp_c16, uint32_t now_ms) {
    if (wire >= SMA_MAX_WIRES)
        return;
    c->sensor_bits[wire] = sensor_bits & (SMA_CH_TC_OPEN | SMA_CH_TC_SHORT | SMA_CH_TC_RANGE | SMA_CH_SENSOR_MISSING);
    if (fresh && !c->sensor_bits[wire]) {
        c->temp_c16[wire] = temp_c16;
        c->temp_t_ms[wire] = now_ms;
        c->have_temp[wire] = 1;
    }
}

void sma_core_set_force_raw(sma_core *c, int32_t raw, uint32_t now_ms) {
    if (!sma_hx_check_push(&c->hx_check, raw, now_ms))
        return; /* not a usable conversion: the force keeps ageing and goes missing after SMA_HX_MISSING_MS */
    c->hx_raw = raw;
    c->hx_t_ms = now_ms;
    c->have_hx = 1;
}

uint8_t sma_tx_admit(uint8_t type, uint8_t len, uint16_t room, uint32_t ms_to_telemetry) {
    if (len > room)
        return 0; /* would block the loop */
    if (type == SMA_T_TELEMETRY || ms_to_telemetry >= SMA_TX_DRAIN_MS)
        return 1;
    return (uint16_t)len + SMA_TX_TELEM_RESERVE <= room;
}

uint32_t sma_core_ms_to_telemetry(const sma_core *c, uint32_t now_ms) {
    int32_t d = (int32_t)(c->next_telem_ms - now_ms);
    return d > 0 ? (uint32_t)d : 0;
}

/* The uncommanded-heat watch of one wire (see SMA_UH_* in sma_core.h), from the duty applied in the last pass. */
static void watch_uncommanded(sma_core *c, uint8_t w, uint32_t now_ms) {
    if (c->applied_duty[w]) {
        c->quiet_armed[w] = 0;
        c->quiet_since_ms[w] = now_ms;
        return;
    }
    if (!c->have_temp[w] || c->sensor_bits[w] || c->uncommanded_latched[w])
        return; /* no usable reading to judge by (the sensor rules turn that wire off anyway) */
    int16_t t = c->temp_c16[w];
    if (!c->quiet_armed[w]) {
        if ((uint32_t)(now_ms - c->quiet_since_ms[w]) < SMA_UH_SETTLE_MS)
            return;
        c->quiet_armed[w] = 1;
        c->quiet_ref_c16[w] = t;
        c->quiet_since_ms[w] = now_ms;
        return;
    }
    if (t < c->quiet_ref_c16[w]) {
        c->quiet_ref_c16[w] = t;
        c->quiet_since_ms[w] = now_ms;
    } else if (t > c->quiet_ref_c16[w] && (uint32_t)(now_ms - c->quiet_since_ms[w]) >= SMA_UH_TRACK_MS) {
        c->quiet_ref_c16[w]++;
        c->quiet_since_ms[w] = now_ms;
    }
    if ((int32_t)t - c->quiet_ref_c16[w] > SMA_UH_RISE_C16)
        c->uncommanded_latched[w] = 1;
}

void sma_core_protect(sma_core *c, uint32_t now_ms) {
    if (!c->wd_tripped && (uint32_t)(now_ms - c->last_cmd_ms) > c->cfg.watchdog_ms) {
        c->wd_tripped = 1;
        memset(c->req_duty, 0, sizeof(c->req_duty));
    }
    /* PING keeps the link but not the heaters: a host whose control loop hangs while its reader thread still
     * pings must not leave the last duty on. Idle (all requests 0) needs no permission. */
    if (!c->wd_tripped && (uint32_t)(now_ms - c->last_heat_ms) > c->cfg.watchdog_ms) {
        for (uint8_t w = 0; w < SMA_MAX_WIRES; w++)
            if (c->req_duty[w])
                c->heat_expired = 1;
        if (c->heat_expired) {
            c->wd_tripped = 1;
            memset(c->req_duty, 0, sizeof(c->req_duty));
        }
    }
    /* First the latches, then the outputs: a latch on one wire cuts the supply of all of them. */
    uint8_t supply_ok = !c->wd_tripped && !c->reset_seen;
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) {
        watch_uncommanded(c, w, now_ms);
        if (c->have_temp[w] && c->temp_c16[w] >= c->cfg.cutoff_c16)
            c->overtemp_latched[w] = 1;
        if (c->overtemp_latched[w] || c->uncommanded_latched[w])
            supply_ok = 0; /* the wire's own MOSFET may be what failed: only the supply switch can stop it */
    }
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++) {
        uint8_t bits = c->sensor_bits[w];
        if (!c->have_temp[w] || (uint32_t)(now_ms - c->temp_t_ms[w]) > c->cfg.stale_ms)
            bits |= SMA_CH_STALE;
        if (c->overtemp_latched[w])
            bits |= SMA_CH_OVERTEMP;
        if (c->uncommanded_latched[w])
            bits |= SMA_CH_UNCOMMANDED;
        uint8_t off = !supply_ok || w >= c->cfg.n_wires ||
                      (bits & (SMA_CH_TC_OPEN | SMA_CH_TC_SHORT | SMA_CH_TC_RANGE | SMA_CH_SENSOR_MISSING | SMA_CH_STALE |
                               SMA_CH_OVERTEMP | SMA_CH_UNCOMMANDED));
        if (off)
            bits |= SMA_CH_HEATER_DISABLED;
        c->applied_duty[w] = off ? 0 : c->req_duty[w];
        c->ch_status[w] = bits;
    }
    c->master_enable = supply_ok;
    uint8_t st = 0;
    if (!c->have_hx || (uint32_t)(now_ms - c->hx_t_ms) > SMA_HX_MISSING_MS)
        st |= SMA_ST_FORCE_MISSING;
    else if (c->hx_raw >= 8388607L || c->hx_raw <= -8388608L)
        st |= SMA_ST_FORCE_SATURATED;
    if (c->wd_tripped)
        st |= SMA_ST_WATCHDOG_TRIPPED;
    if (c->reset_seen)
        st |= SMA_ST_RESET_SEEN;
    if (c->heat_expired)
        st |= SMA_ST_HEAT_EXPIRED;
    if (c->hx_check.flags & (SMA_HX_STUCK_LOW | SMA_HX_STUCK_VALUE))
        st |= SMA_ST_FORCE_STUCK;
    if (!c->master_enable)
        st |= SMA_ST_SUPPLY_OFF;
    c->status = st;
}

int32_t sma_core_force_mn(const sma_core *c) {
    float f = (float)(c->hx_raw - c->cfg.hx_tare) * c->cfg.hx_scale_n * 1000.0f;
    if (f > 2.0e9f)
        return 2000000000L;
    if (f < -2.0e9f)
        return -2000000000L;
    return (int32_t)(f < 0 ? f - 0.5f : f + 0.5f);
}

uint8_t sma_core_telemetry_payload(const sma_core *c, uint32_t now_ms, uint8_t *out) {
    uint8_t n = c->cfg.n_wires;
    uint8_t *p = out;
    sma_put_u32(p, now_ms);
    p[4] = c->status;
    p[5] = n;
    sma_put_u16(p + 6, c->dec.crc_errors);
    p += 8;
    for (uint8_t w = 0; w < n; w++) {
        uint32_t age = c->have_temp[w] ? now_ms - c->temp_t_ms[w] : 0xFFFFu;
        /* A faulty sensor's last value must not look current: send the invalid marker instead. */
        sma_put_u16(p, (uint16_t)(c->sensor_bits[w] ? SMA_TEMP_INVALID : c->temp_c16[w]));
        sma_put_u16(p + 2, age > 0xFFFFu ? 0xFFFFu : (uint16_t)age);
        sma_put_u16(p + 4, c->applied_duty[w]);
        p[6] = c->ch_status[w];
        p += 7;
    }
    sma_put_u32(p, (uint32_t)c->hx_raw);
    sma_put_u32(p + 4, (uint32_t)sma_core_force_mn(c));
    p += 8;
    /* v2 extension: the force sample's age, the HX711 checks, link and bus health, which chip each wire has. */
    uint32_t hx_age = c->have_hx ? now_ms - c->hx_t_ms : 0xFFFFu;
    sma_put_u16(p, hx_age > 0xFFFFu ? 0xFFFFu : (uint16_t)hx_age);
    p[2] = c->hx_check.flags;
    p[3] = c->i2c_recoveries;
    sma_put_u16(p + 4, c->tx_dropped);
    p += 6;
    for (uint8_t w = 0; w < n; w++) {
        p[0] = c->chip_id[w];
        p[1] = c->chip_resets[w];
        p += 2;
    }
    return (uint8_t)(p - out);
}

void sma_core_update(sma_core *c, uint32_t now_ms) {
    sma_core_protect(c, now_ms);
    if ((int32_t)(now_ms - c->next_telem_ms) >= 0) {
        uint8_t p[SMA_TELEM_LEN(SMA_MAX_WIRES)];
        uint8_t n = sma_core_telemetry_payload(c, now_ms, p);
        send(c, SMA_T_TELEMETRY, p, n);
        /* Absolute deadlines keep the period exact; after a long stall restart from now instead of bursting. */
        c->next_telem_ms += c->cfg.telem_period_ms;
        if ((int32_t)(now_ms - c->next_telem_ms) >= 0)
            c->next_telem_ms = now_ms + c->cfg.telem_period_ms;
    }
}
