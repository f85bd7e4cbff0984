/* Host tests of the firmware core: shared vectors, a randomized decoder fuzz and the protection logic.
 * Build and run: make -C firmware test   (compiled with -fsanitize=address,undefined)
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../core/sma_core.h"

static int failures, checks;

#define CHECK(cond, ...)                                                                                               \
    do {                                                                                                               \
        checks++;                                                                                                      \
        if (!(cond)) {                                                                                                 \
            failures++;                                                                                                \
            fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                                            \
            fprintf(stderr, __VA_ARGS__);                                                                              \
            fputc('\n', stderr);                                                                                       \
        }                                                                                                              \
    } while (0)

/* ---- capture of what the core transmits ---------------------------------------------------------------------- */

typedef struct {
    uint8_t bytes[4096];
    size_t n;
} txbuf;

static void tx_capture(const uint8_t *frame, uint8_t len, void *ctx) {
    txbuf *t = (txbuf *)ctx;
    if (t->n + len <= sizeof(t->bytes)) {
        memcpy(t->bytes + t->n, frame, len);
        t->n += len;
    }
}

/* Decode everything captured so far into frames (returns the count, fills up to max). */
static int tx_frames(const txbuf *t, sma_frame *out, int max) {
    sma_decoder d;
    sma_frame f;
    int k = 0;
    sma_decoder_init(&d);
    for (size_t i = 0; i < t->n; i++) {
        if (sma_decoder_push(&d, t->bytes[i], &f)) {
            do {
                if (k < max)
                    out[k] = f;
                k++;
            } while (sma_decoder_next(&d, &f));
        }
    }
    return k;
}

static void feed(sma_core *c, const uint8_t *bytes, size_t n, uint32_t now) {
    for (size_t i = 0; i < n; i++)
        sma_core_rx_byte(c, bytes[i], now);
}

static void send_cmd(sma_core *c, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, uint32_t now) {
    uint8_t fr[SMA_MAX_FRAME];
    uint8_t n = sma_encode(type, seq, payload, len, fr);
    feed(c, fr, n, now);
}

static uint8_t duty_seq; /* a host numbers its frames: each SET_DUTY here carries a new SEQ */

static void send_duty_seq(sma_core *c, uint8_t seq, uint16_t d0, uint16_t d1, uint16_t d2, uint16_t d3, uint32_t now) {
    uint8_t p[9] = {4};
    uint16_t d[4] = {d0, d1, d2, d3};
    for (int i = 0; i < 4; i++)
        sma_put_u16(p + 1 + 2 * i, d[i]);
    send_cmd(c, SMA_T_SET_DUTY, seq, p, 9, now);
}

static void send_duty(sma_core *c, uint16_t d0, uint16_t d1, uint16_t d2, uint16_t d3, uint32_t now) {
    send_duty_seq(c, ++duty_seq, d0, d1, d2, d3, now);
}

static void clear_fault(sma_core *c, uint32_t now) { send_cmd(c, SMA_T_CLEAR_FAULT, 0, NULL, 0, now); }

/* CLEAR_FAULT with the operator's release of the temperature latches. */
static void release_latches(sma_core *c, uint32_t now) {
    uint8_t flags = SMA_CLEAR_TEMP_LATCHES;
    send_cmd(c, SMA_T_CLEAR_FAULT, 0, &flags, 1, now);
}

static uint8_t last_ack_result(const txbuf *t) {
    sma_frame f[256];
    int n = tx_frames(t, f, 256);
    for (int i = (n < 256 ? n : 256) - 1; i >= 0; i--)
        if (f[i].type == SMA_T_ACK)
            return f[i].payload[2];
    return 0xFF;
}

/* All four sensors reading temp at now (fresh conversion). */
static void temps(sma_core *c, int16_t t_c16, uint32_t now) {
    for (uint8_t w = 0; w < SMA_MAX_WIRES; w++)
        sma_core_set_temp(c, w, 0, 1, t_c16, now);
}

/* ---- a minimal reader for test_vectors.json (one vector per line, flat fields) ------------------------------- */

static const char *find_key(const char *line, const char *key) {
    char pat[64];
    snprintf(pat, sizeof pat, "\"%s\": ", key);
    const char *p = strstr(line, pat);
    return p ? p + strlen(pat) : NULL;
}

static int has_key(const char *line, const char *key) { return find_key(line, key) != NULL; }

static double num(const char *line, const char *key) {
    const char *p = find_key(line, key);
    if (!p) {
        fprintf(stderr, "vector line lacks key %s: %.80s\n", key, line);
        failures++;
        return 0;
    }
    return strtod(p, NULL);
}

static void str(const char *line, const char *key, char *out, size_t max) {
    const char *p = find_key(line, key);
    out[0] = 0;
    if (!p || *p != '"')
        return;
    p++;
    size_t i = 0;
    while (*p && *p != '"' && i + 1 < max)
        out[i++] = *p++;
    out[i] = 0;
}

static size_t unhex(const char *hex, uint8_t *out, size_t max) {
    size_t n = 0;
    while (hex[0] && hex[1] && n < max) {
        unsigned v;
        sscanf(hex, "%2x", &v);
        out[n++] = (uint8_t)v;
        hex += 2;
    }
    return n;
}

static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *s = malloc((size_t)n + 1);
    if (fread(s, 1, (size_t)n, f) != (size_t)n) {
        fclose(f);
        free(s);
        return NULL;
    }
    s[n] = 0;
    fclose(f);
    return s;
}

static int same_bytes(const uint8_t *a, size_t na, const uint8_t *b, size_t nb) { return na == nb && !memcmp(a, b, na); }

static void hexdump(const char *what, const uint8_t *b, size_t n) {
    fprintf(stderr, "  %s:", what);
    for (size_t i = 0; i < n; i++)
        fprintf(stderr, "%02x", b[i]);
    fputc('\n', stderr);
}

/* Rebuild an MCU frame from its fields with the firmware's own code; 0 when the type is not an MCU frame. */
static size_t build_mcu_frame(const char *line, uint8_t type, uint8_t seq, uint8_t *out) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    t.n = 0;
    c.tx_seq = seq;
    if (type == SMA_T_HELLO) {
        char ver[64];
        str(line, "fw_version", ver, sizeof ver);
        CHECK(!strcmp(ver, SMA_FW_VERSION), "vector fw_version %s != firmware %s", ver, SMA_FW_VERSION);
        c.cfg.n_wires = (uint8_t)num(line, "n_wires");
        c.sensors_found = (uint8_t)num(line, "sensors_found");
        c.reset_flags = (uint8_t)num(line, "reset_flags");
        CHECK((int)num(line, "proto_version") == SMA_PROTO_VERSION, "proto version");
        CHECK((int)num(line, "max_wires") == SMA_MAX_WIRES, "max wires");
        sma_core_send_hello(&c);
    } else if (type == SMA_T_ACK) {
        /* Provoke the ACK: the command it acknowledges, with its sequence number. */
        uint8_t acked = (uint8_t)num(line, "acked_type");
        send_cmd(&c, acked, (uint8_t)num(line, "acked_seq"), NULL, 0, 10);
        CHECK(last_ack_result(&t) == (uint8_t)num(line, "result"), "ack result");
    } else if (type == SMA_T_CONFIG) {
        c.cfg.telem_period_ms = (uint16_t)num(line, "telem_period_ms");
        c.cfg.watchdog_ms = (uint16_t)num(line, "watchdog_ms");
        c.cfg.cutoff_c16 = (int16_t)num(line, "cutoff_c16");
        c.cfg.stale_ms = (uint16_t)num(line, "stale_ms");
        c.cfg.n_wires = (uint8_t)num(line, "n_wires");
        c.cfg.hx_tare = (int32_t)num(line, "hx_tare");
        c.cfg.hx_scale_n = (float)num(line, "hx_scale_n");
        send_cmd(&c, SMA_T_GET_CONFIG, 0, NULL, 0, 10);
    } else if (type == SMA_T_TELEMETRY) {
        uint32_t now = (uint32_t)num(line, "t_ms");
        c.status = (uint8_t)num(line, "status");
        c.cfg.n_wires = (uint8_t)num(line, "n_wires");
        c.dec.crc_errors = (uint16_t)num(line, "mcu_crc_errors");
        c.cfg.hx_tare = (int32_t)num(line, "hx_tare");
        c.cfg.hx_scale_n = (float)num(line, "hx_scale_n");
        c.hx_raw = (int32_t)num(line, "hx_raw");
        for (int w = 0; w < c.cfg.n_wires; w++) {
            char k[32];
            snprintf(k, sizeof k, "w%d_temp_c16", w);
            c.temp_c16[w] = (int16_t)num(line, k);
            snprintf(k, sizeof k, "w%d_age_ms", w);
            uint32_t age = (uint32_t)num(line, k);
            c.have_temp[w] = age != 0xFFFF;
            c.temp_t_ms[w] = now - age;
            snprintf(k, sizeof k, "w%d_duty", w);
            c.applied_duty[w] = (uint16_t)num(line, k);
            snprintf(k, sizeof k, "w%d_status", w);
            c.ch_status[w] = (uint8_t)num(line, k);
            c.sensor_bits[w] = c.ch_status[w] & (SMA_CH_TC_OPEN | SMA_CH_TC_SHORT | SMA_CH_SENSOR_MISSING);
        }
        uint32_t hx_age = (uint32_t)num(line, "force_age_ms");
        c.have_hx = hx_age != 0xFFFF;
        c.hx_t_ms = now - hx_age;
        c.hx_check.flags = (uint8_t)num(line, "force_flags");
        c.i2c_recoveries = (uint8_t)num(line, "i2c_recoveries");
        c.tx_dropped = (uint16_t)num(line, "tx_dropped");
        for (int w = 0; w < c.cfg.n_wires; w++) {
            char k[32];
            snprintf(k, sizeof k, "w%d_chip", w);
            c.chip_id[w] = (uint8_t)num(line, k);
            snprintf(k, sizeof k, "w%d_chip_resets", w);
            c.chip_resets[w] = (uint8_t)num(line, k);
        }
        CHECK(sma_core_force_mn(&c) == (int32_t)num(line, "force_mn"), "force_mn %ld", (long)sma_core_force_mn(&c));
        uint8_t p[64];
        uint8_t n = sma_core_telemetry_payload(&c, now, p);
        return sma_encode(SMA_T_TELEMETRY, seq, p, n, out);
    } else {
        return 0;
    }
    memcpy(out, t.bytes, t.n);
    return t.n;
}

/* A host command: feed it to a fresh core and check what it did. */
static void check_command(const char *line, const char *name, uint8_t type, const uint8_t *fr, size_t n) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    clear_fault(&c, 0); /* a connected host has cleared the boot flag: SET_DUTY is taken */
    t.n = 0;
    feed(&c, fr, n, 5);
    int result = (int)num(line, "result");
    sma_frame out[8];
    int k = tx_frames(&t, out, 8);
    CHECK(k == 1, "%s: core answered %d frames", name, k);
    if (result >= 0) {
        CHECK(k >= 1 && out[0].type == SMA_T_ACK && out[0].payload[0] == type && out[0].payload[1] == fr[3] &&
                  out[0].payload[2] == result,
              "%s: expected ACK result %d", name, result);
    } else if (type == SMA_T_HELLO_REQ) {
        CHECK(k >= 1 && out[0].type == SMA_T_HELLO, "%s: no HELLO", name);
    } else if (type == SMA_T_GET_CONFIG) {
        CHECK(k >= 1 && out[0].type == SMA_T_CONFIG && out[0].len == 17, "%s: no CONFIG", name);
    }
    if (type == SMA_T_SET_DUTY) {
        for (int w = 0; w < 4; w++) {
            char key[16];
            snprintf(key, sizeof key, "d%d", w);
            CHECK(c.req_duty[w] == (uint16_t)num(line, key), "%s: duty %d = %u", name, w, c.req_duty[w]);
        }
    }
    if (type == SMA_T_SET_CONFIG && result == SMA_R_OK) {
        int param = (int)num(line, "param");
        long v = (long)num(line, "value");
        CHECK(c.cfg_dirty, "%s: config not marked for EEPROM", name);
        if (param == SMA_P_WATCHDOG_MS) CHECK(c.cfg.watchdog_ms == v, "%s", name);
        if (param == SMA_P_CUTOFF_C16) CHECK(c.cfg.cutoff_c16 == v, "%s", name);
        if (param == SMA_P_HX_TARE) CHECK(c.cfg.hx_tare == v, "%s", name);
        if (param == SMA_P_HX_SCALE) CHECK(fabsf(c.cfg.hx_scale_n - 5e-5f) < 1e-12f, "%s", name);
    }
    if (type == SMA_T_SET_CONFIG && result != SMA_R_OK) {
        sma_config d;
        memset(&d, 0, sizeof d);
        sma_config_defaults(&d);
        CHECK(!memcmp(&c.cfg, &d, sizeof d) && !c.cfg_dirty, "%s: refused config changed something", name);
    }
}

static void test_vectors(const char *path) {
    char *text = read_file(path);
    CHECK(text != NULL, "cannot read %s", path);
    if (!text)
        return;
    int count = 0;
    for (char *line = strtok(text, "\n"); line; line = strtok(NULL, "\n")) {
        if (!has_key(line, "kind"))
            continue;
        count++;
        char kind[16], name[64], hex[1024];
        uint8_t bytes[512];
        str(line, "kind", kind, sizeof kind);
        str(line, "name", name, sizeof name);
        if (!strcmp(kind, "crc")) {
            char ascii[64];
            str(line, "ascii", ascii, sizeof ascii);
            uint16_t crc = sma_crc16(0xFFFF, (const uint8_t *)ascii, strlen(ascii));
            CHECK(crc == (uint16_t)num(line, "crc"), "%s: crc %04x", name, crc);
            continue;
        }
        str(line, "hex", hex, sizeof hex);
        size_t n = unhex(hex, bytes, sizeof bytes);
        sma_decoder d;
        sma_decoder_init(&d);
        sma_frame f, got[8];
        int k = 0;
        for (size_t i = 0; i < n; i++)
            if (sma_decoder_push(&d, bytes[i], &f))
                do {
                    if (k < 8)
                        got[k] = f;
                    k++;
                } while (sma_decoder_next(&d, &f));
        if (!strcmp(kind, "frame")) {
            uint8_t type = (uint8_t)num(line, "type"), seq = (uint8_t)num(line, "seq");
            char phex[256];
            uint8_t payload[64];
            str(line, "payload_hex", phex, sizeof phex);
            size_t np = unhex(phex, payload, sizeof payload);
            CHECK(k == 1, "%s: decoded %d frames", name, k);
            if (k == 1)
                CHECK(got[0].type == type && got[0].seq == seq && same_bytes(got[0].payload, got[0].len, payload, np),
                      "%s: decoded fields differ", name);
            uint8_t enc[SMA_MAX_FRAME];
            uint8_t ne = sma_encode(type, seq, payload, (uint8_t)np, enc);
            CHECK(same_bytes(enc, ne, bytes, n), "%s: encoding differs", name);
            uint8_t built[SMA_MAX_FRAME * 2];
            size_t nb = build_mcu_frame(line, type, seq, built);
            if (nb) {
                CHECK(same_bytes(built, nb, bytes, n), "%s: the firmware builds other bytes from these fields", name);
                if (!same_bytes(built, nb, bytes, n)) {
                    hexdump("firmware", built, nb);
                    hexdump("vector  ", bytes, n);
                }
            } else {
                check_command(line, name, type, bytes, n);
            }
        } else if (!strcmp(kind, "invalid")) {
            CHECK(k == 0, "%s: accepted %d frames", name, k);
            CHECK(d.crc_errors == (uint16_t)num(line, "crc_errors"), "%s: crc errors %u", name, d.crc_errors);
        } else if (!strcmp(kind, "stream")) {
            CHECK(k == (int)num(line, "frames"), "%s: %d frames", name, k);
            CHECK(d.crc_errors == (uint16_t)num(line, "crc_errors"), "%s: crc errors %u", name, d.crc_errors);
            CHECK(d.junk_bytes == (uint16_t)num(line, "junk_bytes"), "%s: junk %u", name, d.junk_bytes);
            const char *s = find_key(line, "seqs");
            for (int i = 0; s && i < k && i < 8; i++) {
                s = strpbrk(s, "0123456789");
                long want = strtol(s, (char **)&s, 10);
                CHECK(got[i].seq == want, "%s: frame %d seq %u != %ld", name, i, got[i].seq, want);
            }
        }
    }
    CHECK(count >= 20, "only %d vectors in %s", count, path);
    printf("vectors: %d checked\n", count);
    free(text);
}

/* ---- randomized decoder fuzz ---------------------------------------------------------------------------------- */

static uint32_t rng_state = 0x12345678u;
static uint32_t rnd(void) { /* xorshift32: deterministic, so a failure reproduces */
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static void test_fuzz_random_bytes(void) {
    /* Pure noise: never crash (ASan/UBSan watch), and anything accepted must be bytes that really are in the stream. */
    static uint8_t stream[1 << 18];
    for (size_t i = 0; i < sizeof stream; i++) {
        uint32_t r = rnd();
        /* Bias towards sync bytes and small lengths so the decoder gets deep into its states. */
        stream[i] = (r & 7) == 0 ? SMA_SYNC0 : (r & 7) == 1 ? SMA_SYNC1 : (r & 7) == 2 ? (uint8_t)((r >> 8) % 80) : (uint8_t)(r >> 8);
    }
    sma_decoder d;
    sma_frame f;
    sma_decoder_init(&d);
    int accepted = 0, fabricated = 0;
    for (size_t i = 0; i < sizeof stream; i++) {
        if (sma_decoder_push(&d, stream[i], &f)) {
            do {
                uint8_t enc[SMA_MAX_FRAME];
                uint8_t n = sma_encode(f.type, f.seq, f.payload, f.len, enc);
                size_t start = i + 1 >= n ? i + 1 - n : 0;
                /* The frame must end at or before byte i and lie within the stream. */
                int found = 0;
                for (size_t s = start >= 2 * SMA_MAX_FRAME ? start - 2 * SMA_MAX_FRAME : 0; s + n <= i + 1 && !found; s++)
                    found = !memcmp(stream + s, enc, n);
                fabricated += !found;
                accepted++;
            } while (sma_decoder_next(&d, &f));
        }
    }
    CHECK(fabricated == 0, "%d accepted frames are not in the stream", fabricated);
    CHECK(d.crc_errors > 100, "noise should produce CRC failures, got %u", d.crc_errors);
    printf("fuzz noise: %zu bytes, %d chance-valid frames, %u crc errors\n", sizeof stream, accepted, d.crc_errors);
}

static void test_fuzz_corrupted_frames(void) {
    /* Streams of valid frames with one corruption each: no corrupt frame accepted, every untouched frame recovered. */
    int rounds = 3000, lost_good = 0, bad_accepted = 0, total_good = 0;
    for (int r = 0; r < rounds; r++) {
        uint8_t stream[12 * SMA_MAX_FRAME + 64];
        size_t n = 0;
        int nf = 2 + (int)(rnd() % 8);
        sma_frame orig[10];
        size_t start[10], len[10];
        for (int i = 0; i < nf; i++) {
            orig[i].type = (uint8_t)rnd();
            orig[i].seq = (uint8_t)i;
            orig[i].len = (uint8_t)(rnd() % (SMA_MAX_PAYLOAD + 1));
            for (int j = 0; j < orig[i].len; j++)
                orig[i].payload[j] = (rnd() & 3) == 0 ? SMA_SYNC0 : (uint8_t)rnd();
            if (rnd() % 4 == 0)
                stream[n++] = (uint8_t)rnd(); /* junk between frames */
            start[i] = n;
            len[i] = sma_encode(orig[i].type, orig[i].seq, orig[i].payload, orig[i].len, stream + n);
            n += len[i];
        }
        int victim = (int)(rnd() % (uint32_t)nf);
        size_t pos = start[victim] + rnd() % len[victim];
        int how = (int)(rnd() % 3);
        if (how == 0) { /* flip bits in one byte */
            stream[pos] ^= (uint8_t)(1 + rnd() % 255);
        } else if (how == 1) { /* delete one byte */
            memmove(stream + pos, stream + pos + 1, n - pos - 1);
            n--;
        } else { /* insert one byte */
            memmove(stream + pos + 1, stream + pos, n - pos);
            stream[pos] = (uint8_t)rnd();
            n++;
        }
        /* Idle filler after the last frame: a candidate whose length was corrupted upwards only fails (and lets the
         * decoder rescan the frames it swallowed) once enough bytes follow, as they always do on a live link. */
        memset(stream + n, 0, SMA_MAX_FRAME);
        n += SMA_MAX_FRAME;
        sma_decoder d;
        sma_frame f;
        sma_decoder_init(&d);
        int seen[10] = {0};
        for (size_t i = 0; i < n; i++) {
            if (sma_decoder_push(&d, stream[i], &f)) {
                do {
                    int ok = f.seq < nf && f.type == orig[f.seq].type && f.len == orig[f.seq].len &&
                             !memcmp(f.payload, orig[f.seq].payload, f.len);
                    /* An insertion before the sync or a deletion of a byte outside the frame may leave it intact. */
                    if (!ok || (f.seq == victim && how == 0))
                        bad_accepted++;
                    else
                        seen[f.seq] = 1;
                } while (sma_decoder_next(&d, &f));
            }
        }
        for (int i = 0; i < nf; i++) {
            if (i == victim)
                continue;
            total_good++;
            lost_good += !seen[i];
        }
    }
    CHECK(bad_accepted == 0, "%d corrupt frames accepted", bad_accepted);
    CHECK(lost_good == 0, "%d of %d untouched frames lost by the resync", lost_good, total_good);
    printf("fuzz corrupted: %d streams, %d untouched frames all recovered\n", rounds, total_good);
}

/* ---- protection logic ----------------------------------------------------------------------------------------- */

static void test_boot_state(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    for (int w = 0; w < 4; w++)
        CHECK(c.applied_duty[w] == 0 && (c.ch_status[w] & SMA_CH_HEATER_DISABLED), "wire %d not off at boot", w);
    CHECK(c.status & SMA_ST_RESET_SEEN, "reset not reported at boot");
    /* A duty request before any temperature reading: stale sensors keep the heater off. */
    send_duty(&c, 5000, 5000, 5000, 5000, 10);
    CHECK(c.applied_duty[0] == 0 && (c.ch_status[0] & SMA_CH_STALE), "heats without a temperature");
    temps(&c, 40 * 16, 20);
    send_duty(&c, 5000, 5000, 5000, 5000, 20);
    /* After a reset nothing heats before CLEAR_FAULT, and the supply's master enable stays low. */
    CHECK(c.applied_duty[0] == 0 && c.req_duty[0] == 0 && !c.master_enable && (c.status & SMA_ST_SUPPLY_OFF),
          "heats after a reset without CLEAR_FAULT");
    clear_fault(&c, 20);
    CHECK(c.applied_duty[0] == 0 && c.master_enable, "CLEAR_FAULT alone heats, or leaves the supply off");
    send_duty(&c, 5000, 5000, 5000, 5000, 20);
    CHECK(c.applied_duty[0] == 5000 && c.ch_status[0] == 0, "duty not applied: %u status %02x", c.applied_duty[0], c.ch_status[0]);
    /* Config from EEPROM that is corrupt falls back to the defaults. */
    sma_config bad;
    memset(&bad, 0xFF, sizeof bad);
    sma_core_init(&c, &bad, 0, tx_capture, &t);
    CHECK(c.cfg.watchdog_ms == 500 && c.cfg.cutoff_c16 == 250 * 16 && c.cfg.telem_period_ms == 100, "bad EEPROM config used");
}

static void test_watchdog(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    send_cmd(&c, SMA_T_CLEAR_FAULT, 0, NULL, 0, 0);
    temps(&c, 40 * 16, 0);
    send_duty(&c, 3000, 3000, 3000, 3000, 0);
    for (uint32_t now = 0; now <= 500; now += 10) {
        temps(&c, 40 * 16, now);
        sma_core_update(&c, now);
    }
    CHECK(c.applied_duty[1] == 3000 && !c.wd_tripped, "tripped at exactly the watchdog time");
    temps(&c, 40 * 16, 501);
    sma_core_update(&c, 501);
    CHECK(c.wd_tripped && (c.status & SMA_ST_WATCHDOG_TRIPPED), "watchdog did not trip after 501 ms");
    for (int w = 0; w < 4; w++)
        CHECK(c.applied_duty[w] == 0 && (c.ch_status[w] & SMA_CH_HEATER_DISABLED), "wire %d still heats", w);
    /* Commands while tripped do not heat; the trip stays latched until cleared. */
    send_duty(&c, 3000, 3000, 3000, 3000, 510);
    CHECK(c.applied_duty[0] == 0 && c.wd_tripped, "heats while tripped");
    send_cmd(&c, SMA_T_CLEAR_FAULT, 0, NULL, 0, 520);
    CHECK(!c.wd_tripped && c.applied_duty[0] == 0, "clearing must not resume old duties");
    send_duty(&c, 3000, 0, 0, 0, 530);
    CHECK(c.applied_duty[0] == 3000, "no heat after clear + new duty");
    /* A frame with a bad CRC does not feed the watchdog; a ping does. */
    uint8_t fr[SMA_MAX_FRAME];
    uint8_t n = sma_encode(SMA_T_PING, 1, NULL, 0, fr);
    fr[n - 1] ^= 1;
    feed(&c, fr, n, 1000);
    temps(&c, 40 * 16, 1031);
    sma_core_update(&c, 1031);
    CHECK(c.wd_tripped, "corrupt frame fed the watchdog");
    CHECK(c.dec.crc_errors == 1, "crc error not counted");
    /* Configurable time. */
    uint8_t p[5] = {SMA_P_WATCHDOG_MS};
    sma_put_u32(p + 1, 200);
    send_cmd(&c, SMA_T_CLEAR_FAULT, 0, NULL, 0, 2000);
    send_cmd(&c, SMA_T_SET_CONFIG, 0, p, 5, 2000);
    temps(&c, 40 * 16, 2201);
    sma_core_update(&c, 2201);
    CHECK(c.wd_tripped, "200 ms watchdog did not trip at 201 ms");
}

static void test_cutoff(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    clear_fault(&c, 0);
    temps(&c, 100 * 16, 0);
    send_duty(&c, 8000, 8000, 8000, 8000, 0);
    CHECK(c.applied_duty[2] == 8000 && c.master_enable, "no heat");
    sma_core_set_temp(&c, 2, 0, 1, 250 * 16, 10);
    send_duty(&c, 8000, 8000, 8000, 8000, 10);
    CHECK(c.applied_duty[2] == 0 && (c.ch_status[2] & SMA_CH_OVERTEMP) && (c.ch_status[2] & SMA_CH_HEATER_DISABLED),
          "wire at the cut-off still heats");
    /* The cut-off drops the supply's master enable: every wire stops (its own MOSFET may be what failed). */
    CHECK(c.applied_duty[1] == 0 && !c.master_enable && (c.status & SMA_ST_SUPPLY_OFF), "supply kept on at the cut-off");
    /* Cooling below the cut-off does not release the latch by itself, nor does clearing while still hot. */
    sma_core_set_temp(&c, 2, 0, 1, 200 * 16, 20);
    send_duty(&c, 8000, 8000, 8000, 8000, 20);
    CHECK(c.applied_duty[2] == 0, "latch released without the host");
    sma_core_set_temp(&c, 2, 0, 1, 260 * 16, 30);
    release_latches(&c, 30);
    send_duty(&c, 8000, 8000, 8000, 8000, 30);
    CHECK(c.applied_duty[2] == 0, "cleared while above the cut-off");
    /* A plain CLEAR_FAULT (what a host sends at connect) never releases a temperature latch, cooled or not. */
    sma_core_set_temp(&c, 2, 0, 1, 100 * 16, 40);
    clear_fault(&c, 40);
    send_duty(&c, 8000, 8000, 8000, 8000, 40);
    CHECK(c.applied_duty[2] == 0 && (c.ch_status[2] & SMA_CH_OVERTEMP), "a plain CLEAR_FAULT released the cut-off latch");
    release_latches(&c, 40);
    send_duty(&c, 8000, 8000, 8000, 8000, 40);
    CHECK(c.applied_duty[2] == 8000 && c.master_enable, "not released after cooling and the operator's release");
    /* Host-set cut-off. */
    uint8_t p[5] = {SMA_P_CUTOFF_C16};
    sma_put_u32(p + 1, 120 * 16);
    send_cmd(&c, SMA_T_SET_CONFIG, 0, p, 5, 50);
    sma_core_set_temp(&c, 0, 0, 1, 121 * 16, 50);
    sma_core_update(&c, 50);
    CHECK(c.applied_duty[0] == 0, "120 degC cut-off ignored");
}

static void test_sensor_faults(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    clear_fault(&c, 0);
    temps(&c, 60 * 16, 0);
    send_duty(&c, 4000, 4000, 4000, 4000, 0);
    sma_core_set_temp(&c, 1, SMA_CH_TC_OPEN, 0, 0, 10);
    sma_core_set_temp(&c, 2, SMA_CH_TC_SHORT, 1, 60 * 16, 10);
    sma_core_set_temp(&c, 3, SMA_CH_SENSOR_MISSING, 0, 0, 10);
    sma_core_set_temp(&c, 0, 0, 1, 60 * 16, 10);
    sma_core_update(&c, 10);
    CHECK(c.applied_duty[0] == 4000, "healthy wire turned off");
    CHECK(c.applied_duty[1] == 0 && (c.ch_status[1] & SMA_CH_TC_OPEN), "open thermocouple heats");
    CHECK(c.applied_duty[2] == 0 && (c.ch_status[2] & SMA_CH_TC_SHORT), "shorted thermocouple heats");
    CHECK(c.applied_duty[3] == 0 && (c.ch_status[3] & SMA_CH_SENSOR_MISSING), "missing sensor heats");
    uint8_t p[64];
    uint8_t n = sma_core_telemetry_payload(&c, 10, p);
    CHECK(n == SMA_TELEM_LEN(4) && n == 16 + 7 * 4 + 6 + 2 * 4, "telemetry length %u", n);
    CHECK((int16_t)sma_get_u16(p + 8 + 7) == SMA_TEMP_INVALID, "open thermocouple reports a temperature");
    /* Stale: a sensor that stops converting turns its wire off after stale_ms. */
    for (uint32_t now = 20; now <= 600; now += 20) {
        sma_core_set_temp(&c, 0, 0, 0, 0, now); /* answered, but no new conversion */
        send_duty(&c, 4000, 0, 0, 0, now);
    }
    CHECK(c.applied_duty[0] == 0 && (c.ch_status[0] & SMA_CH_STALE), "stale temperature still heats");
    sma_core_set_temp(&c, 0, 0, 1, 60 * 16, 620);
    send_duty(&c, 4000, 0, 0, 0, 620);
    CHECK(c.applied_duty[0] == 4000, "fresh reading does not restore heating");
    /* Wires beyond n_wires never heat. */
    uint8_t q[5] = {SMA_P_N_WIRES};
    sma_put_u32(q + 1, 1);
    send_cmd(&c, SMA_T_SET_CONFIG, 0, q, 5, 630);
    temps(&c, 60 * 16, 630);
    send_duty(&c, 4000, 4000, 4000, 4000, 630);
    CHECK(c.applied_duty[0] == 4000 && c.applied_duty[1] == 0, "wire beyond n_wires heats");
}

static void test_telemetry_period_and_force(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    t.n = 0;
    for (uint32_t now = 0; now <= 1000; now++) {
        if (now % 12 == 0)
            sma_core_set_force_raw(&c, 84000 + 20000 + (int32_t)(now / 12 % 2), now); /* a real ADC has noise */
        sma_core_update(&c, now);
    }
    sma_frame f[32];
    int k = tx_frames(&t, f, 32);
    CHECK(k == 10, "%d telemetry frames in 1 s at 100 ms", k);
    for (int i = 0; i < k && i < 32; i++) {
        CHECK(f[i].type == SMA_T_TELEMETRY && f[i].seq == (uint8_t)i, "frame %d: type %02x seq %u", i, f[i].type, f[i].seq);
        CHECK(sma_get_u32(f[i].payload) == (uint32_t)(100 * (i + 1)), "frame %d at %lu ms", i, (unsigned long)sma_get_u32(f[i].payload));
    }
    /* Force with tare and scale from the host. */
    uint8_t p[5] = {SMA_P_HX_TARE};
    sma_put_u32(p + 1, 84000);
    send_cmd(&c, SMA_T_SET_CONFIG, 0, p, 5, 1001);
    CHECK(sma_core_force_mn(&c) == 1000, "force %ld mN, want 1000", (long)sma_core_force_mn(&c));
    CHECK(!(c.status & SMA_ST_FORCE_MISSING), "force missing while converting");
    sma_core_update(&c, 1600);
    CHECK(c.status & SMA_ST_FORCE_MISSING, "HX711 silence not reported");
    /* The period is configurable. */
    uint8_t q[5] = {SMA_P_TELEM_PERIOD_MS};
    sma_put_u32(q + 1, 50);
    send_cmd(&c, SMA_T_SET_CONFIG, 0, q, 5, 2000);
    t.n = 0;
    for (uint32_t now = 2000; now <= 2500; now++)
        sma_core_update(&c, now);
    k = tx_frames(&t, f, 32);
    CHECK(k == 10, "%d frames in 500 ms at 50 ms", k);
    /* Refused values leave the config alone. */
    sma_put_u32(q + 1, 5);
    send_cmd(&c, SMA_T_SET_CONFIG, 0, q, 5, 2600);
    CHECK(c.cfg.telem_period_ms == 50 && last_ack_result(&t) == SMA_R_BAD_VALUE, "5 ms period accepted");
}


/* Only SET_DUTY renews the permission to heat: pings keep the link up but let the heaters go off. */
static void test_heat_permission(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    send_cmd(&c, SMA_T_CLEAR_FAULT, 0, NULL, 0, 0);
    temps(&c, 40 * 16, 0);
    send_duty(&c, 3000, 0, 0, 0, 0);
    uint32_t off_at = 0;
    for (uint32_t now = 10; now <= 2000; now += 10) {
        temps(&c, 40 * 16, now);
        if (now % 100 == 0)
            send_cmd(&c, SMA_T_PING, (uint8_t)now, NULL, 0, now);
        sma_core_update(&c, now);
        if (!off_at && c.applied_duty[0] == 0)
            off_at = now;
    }
    CHECK(off_at > 500 && off_at <= 510, "pings alone kept the heater on until %lu ms", (unsigned long)off_at);
    CHECK(c.heat_expired && (c.status & SMA_ST_HEAT_EXPIRED) && (c.status & SMA_ST_WATCHDOG_TRIPPED),
          "heat expiry not reported: status %02x", c.status);
    CHECK(c.req_duty[0] == 0, "expired request kept");
    /* Latched like the link watchdog: a new duty alone does not heat, clear + duty does. */
    send_duty(&c, 3000, 0, 0, 0, 2010);
    CHECK(c.applied_duty[0] == 0, "heats again after expiry without clearing");
    send_cmd(&c, SMA_T_CLEAR_FAULT, 0, NULL, 0, 2020);
    CHECK(!(c.status & SMA_ST_HEAT_EXPIRED), "expiry not cleared");
    send_duty(&c, 3000, 0, 0, 0, 2030);
    CHECK(c.applied_duty[0] == 3000, "no heat after clear + duty");
    /* SET_DUTY every period keeps heating for as long as it comes. */
    for (uint32_t now = 2030; now <= 5000; now += 200) {
        temps(&c, 40 * 16, now);
        send_duty(&c, 3000, 0, 0, 0, now);
        sma_core_update(&c, now);
    }
    CHECK(c.applied_duty[0] == 3000 && !c.wd_tripped, "SET_DUTY every 200 ms tripped");
    /* Idle (all duties 0) with pings only: nothing to switch off, no fault. */
    send_duty(&c, 0, 0, 0, 0, 5000);
    for (uint32_t now = 5000; now <= 8000; now += 100) {
        temps(&c, 40 * 16, now);
        send_cmd(&c, SMA_T_PING, 1, NULL, 0, now);
        sma_core_update(&c, now);
    }
    CHECK(!c.wd_tripped && !c.heat_expired, "an idle rig that pings faulted: status %02x", c.status);
    send_duty(&c, 2000, 0, 0, 0, 8000);
    CHECK(c.applied_duty[0] == 2000, "no heat after an idle spell");
}

/* MCP9600 vs MCP9601: which status bits mean what, and the configuration check. */
static void test_mcp_rules(void) {
    CHECK(sma_mcp_known_id(0x40) && sma_mcp_known_id(0x41) && !sma_mcp_known_id(0x00) && !sma_mcp_known_id(0xFF),
          "device ids");
    CHECK(sma_mcp_status_bits(SMA_MCP_ID_9600, 0x10) == SMA_CH_TC_RANGE, "MCP9600 bit 4 is input range, not open");
    CHECK(sma_mcp_status_bits(SMA_MCP_ID_9600, 0x20) == 0, "MCP9600 bit 5 is unimplemented");
    CHECK(sma_mcp_status_bits(SMA_MCP_ID_9600, 0x40 | 0x80) == 0, "update flags are not faults");
    CHECK(sma_mcp_status_bits(SMA_MCP_ID_9601, 0x10) == SMA_CH_TC_OPEN, "MCP9601 bit 4 is open circuit");
    CHECK(sma_mcp_status_bits(SMA_MCP_ID_9601, 0x20) == SMA_CH_TC_SHORT, "MCP9601 bit 5 is short circuit");
    CHECK(sma_mcp_config_ok(SMA_MCP_SENSOR_CFG, SMA_MCP_DEVICE_CFG), "own config not recognised");
    CHECK(!sma_mcp_config_ok(0x00, 0x00), "a chip reset to defaults (18-bit) looks configured");
    /* An input-range fault switches the wire off like open/short. */
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    clear_fault(&c, 0);
    temps(&c, 60 * 16, 0);
    send_duty(&c, 4000, 4000, 0, 0, 0);
    sma_core_set_temp(&c, 1, SMA_CH_TC_RANGE, 1, 60 * 16, 10);
    sma_core_update(&c, 10);
    CHECK(c.applied_duty[0] == 4000 && c.applied_duty[1] == 0 && (c.ch_status[1] & SMA_CH_TC_RANGE), "input range heats");
}

/* HX711: stuck-low DOUT, stuck values, settling at 10 and 80 Hz, and the force age in telemetry. */
static void test_hx711_checks(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    /* 80 Hz, noisy: usable after 50 ms settling. */
    uint32_t now = 0;
    int used_at = -1;
    for (int k = 0; k < 40; k++, now = (uint32_t)(k * 25 / 2)) {
        sma_core_set_force_raw(&c, 100000 + (k * 7919) % 41, now);
        if (used_at < 0 && c.have_hx)
            used_at = (int)now;
    }
    CHECK(used_at >= 50 && used_at < 70, "80 Hz usable at %d ms", used_at);
    CHECK(!(c.hx_check.flags & (SMA_HX_RATE_10HZ | SMA_HX_STUCK_LOW | SMA_HX_STUCK_VALUE)), "80 Hz flags %02x", c.hx_check.flags);
    uint8_t p[64];
    sma_core_protect(&c, now + 30);
    sma_core_telemetry_payload(&c, now + 30, p);
    uint8_t *ext = p + 8 + 7 * 4 + 8;
    CHECK(sma_get_u16(ext) >= 30 && sma_get_u16(ext) <= 43, "force age %u ms", sma_get_u16(ext));
    /* Stuck low: DOUT low at every poll (1 ms apart) reading zero counts. */
    uint32_t t0 = now + 30;
    for (uint32_t k = 0; k < 20; k++)
        sma_core_set_force_raw(&c, 0, t0 + k);
    sma_core_protect(&c, t0 + 20);
    CHECK((c.hx_check.flags & SMA_HX_STUCK_LOW) && (c.status & SMA_ST_FORCE_STUCK), "stuck-low not flagged: %02x", c.hx_check.flags);
    CHECK(c.hx_raw != 0, "a stuck-low zero was taken as a reading");
    for (uint32_t k = 20; k < 600; k++)
        sma_core_set_force_raw(&c, 0, t0 + k);
    sma_core_protect(&c, t0 + 600);
    CHECK(c.status & SMA_ST_FORCE_MISSING, "stuck-low force not missing after 500 ms");
    /* Stuck value at the normal rate: flagged after SMA_HX_SAME_LIMIT identical counts. */
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    now = 0;
    for (int k = 0; k < 20; k++, now += 12)
        sma_core_set_force_raw(&c, 100000 + k % 3, now);
    CHECK(!(c.hx_check.flags & SMA_HX_STUCK_VALUE), "noisy readings flagged stuck");
    for (int k = 0; k < SMA_HX_SAME_LIMIT; k++, now += 12)
        sma_core_set_force_raw(&c, 123456, now);
    sma_core_protect(&c, now);
    CHECK((c.hx_check.flags & SMA_HX_STUCK_VALUE) && (c.status & SMA_ST_FORCE_STUCK), "stuck value not flagged");
    sma_core_set_force_raw(&c, 123470, now + 12);
    sma_core_protect(&c, now + 12);
    CHECK(!(c.status & SMA_ST_FORCE_STUCK) && c.hx_raw == 123470, "recovered readings not used");
    /* A rail is saturation, not stuck. */
    for (int k = 0; k < 30; k++)
        sma_core_set_force_raw(&c, 8388607, now + 24 + 12 * (uint32_t)k);
    CHECK(!(c.hx_check.flags & SMA_HX_STUCK_VALUE), "saturation reported as stuck");
    /* 10 Hz module: the rate is recognised and it settles for 400 ms. */
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    used_at = -1;
    for (int k = 0; k < 10; k++) {
        sma_core_set_force_raw(&c, 90000 + k * 13 % 5, (uint32_t)(1000 + 100 * k));
        if (used_at < 0 && c.have_hx)
            used_at = 100 * k;
    }
    CHECK(c.hx_check.flags & SMA_HX_RATE_10HZ, "10 Hz not recognised: %02x", c.hx_check.flags);
    CHECK(used_at == 400, "10 Hz usable after %d ms, want 400", used_at);
    sma_core_protect(&c, 1950);
    CHECK(!(c.status & (SMA_ST_FORCE_MISSING | SMA_ST_FORCE_STUCK)), "10 Hz module reported faulty: %02x", c.status);
    /* Powered down and back: it settles again. */
    sma_core_set_force_raw(&c, 90001, 3000);
    CHECK(c.hx_check.flags & SMA_HX_SETTLING, "restart not settled again");
}

/* Answers yield to telemetry when the transmit buffer is short of room. */
static void test_tx_admission(void) {
    uint8_t tel = SMA_HEADER_LEN + 2 + SMA_TELEM_LEN(4);
    CHECK(tel <= SMA_MAX_FRAME, "telemetry frame %u bytes exceeds a frame", tel);
    CHECK(sma_tx_admit(SMA_T_TELEMETRY, tel, tel, 0), "telemetry refused with room for it");
    CHECK(!sma_tx_admit(SMA_T_TELEMETRY, tel, tel - 1, 0), "telemetry admitted without room (it would block)");
    /* Just before telemetry is due, answers leave it room ... */
    CHECK(sma_tx_admit(SMA_T_ACK, 10, 10 + SMA_TX_TELEM_RESERVE, 5), "ACK refused with room to spare");
    CHECK(!sma_tx_admit(SMA_T_ACK, 10, 9 + SMA_TX_TELEM_RESERVE, 5), "ACK ate the telemetry's room");
    /* ... at other times they only must not block (right after a telemetry frame, its ACK still goes out). */
    CHECK(sma_tx_admit(SMA_T_ACK, 10, 127 - tel, SMA_TX_DRAIN_MS), "ACK right after telemetry dropped");
    CHECK(!sma_tx_admit(SMA_T_ACK, 10, 9, 50), "ACK admitted without room (it would block)");
    CHECK(SMA_TX_TELEM_RESERVE + 10 <= 127, "TX buffer of 128 cannot hold an ACK and a telemetry frame");
    sma_core c;
    txbuf t = {.n = 0};
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    CHECK(sma_core_ms_to_telemetry(&c, 30) == 70 && sma_core_ms_to_telemetry(&c, 130) == 0, "time to telemetry");
}


/* Only a fresh SET_DUTY renews the permission to heat: not CLEAR_FAULT, not a replayed frame, not an older SEQ. */
static void test_fresh_duty_only(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    clear_fault(&c, 0);
    temps(&c, 40 * 16, 0);
    send_duty_seq(&c, 10, 3000, 0, 0, 0, 0);
    CHECK(c.applied_duty[0] == 3000, "no heat from a fresh SET_DUTY");
    /* The same frame byte for byte every 100 ms: refused as a replay, so the permission runs out. */
    uint32_t off_at = 0;
    for (uint32_t now = 10; now <= 1500; now += 10) {
        temps(&c, 40 * 16, now);
        if (now % 100 == 0) {
            send_duty_seq(&c, 10, 3000, 0, 0, 0, now);
            CHECK(last_ack_result(&t) == SMA_R_OLD_SEQ, "replay at %lu ms not refused", (unsigned long)now);
        }
        sma_core_update(&c, now);
        if (!off_at && c.applied_duty[0] == 0)
            off_at = now;
    }
    CHECK(off_at > 500 && off_at <= 510, "a replayed SET_DUTY kept the heater on until %lu ms", (unsigned long)off_at);
    /* CLEAR_FAULT every 100 ms: it drops the request at once and renews nothing. */
    clear_fault(&c, 1500);
    send_duty_seq(&c, 11, 3000, 0, 0, 0, 1500);
    CHECK(c.applied_duty[0] == 3000, "no heat after clear + fresh duty");
    int heated_after_clear = 0;
    for (uint32_t now = 1510; now <= 4500; now += 10) {
        temps(&c, 40 * 16, now);
        if (now % 100 == 0)
            clear_fault(&c, now);
        sma_core_update(&c, now);
        if (now >= 1600 && c.applied_duty[0])
            heated_after_clear = 1;
    }
    CHECK(!heated_after_clear, "CLEAR_FAULT kept a heater on");
    /* Older SEQs are refused, newer ones (across the wrap) taken; after CLEAR_FAULT any SEQ starts a new count. */
    clear_fault(&c, 4500);
    send_duty_seq(&c, 250, 1000, 0, 0, 0, 4500);
    send_duty_seq(&c, 249, 2000, 0, 0, 0, 4510);
    CHECK(c.req_duty[0] == 1000 && last_ack_result(&t) == SMA_R_OLD_SEQ, "an older SEQ was taken");
    send_duty_seq(&c, 3, 2500, 0, 0, 0, 4520);
    CHECK(c.req_duty[0] == 2500 && last_ack_result(&t) == SMA_R_OK, "a SEQ past the wrap was refused");
    clear_fault(&c, 4530);
    send_duty_seq(&c, 0, 1500, 0, 0, 0, 4540);
    CHECK(c.req_duty[0] == 1500, "a reconnected host's first SET_DUTY refused");
    /* A refused (replayed) SET_DUTY does not feed the link watchdog either. */
    uint32_t fed = c.last_cmd_ms;
    send_duty_seq(&c, 0, 1500, 0, 0, 0, 4600);
    CHECK(c.last_cmd_ms == fed, "a replay fed the link watchdog");
}

/* The configuration can only be made stricter than the build's ceilings; every type checks its payload length. */
static void test_ceilings_and_lengths(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    uint8_t p[5] = {SMA_P_CUTOFF_C16};
    sma_put_u32(p + 1, 250 * 16 + 1);
    send_cmd(&c, SMA_T_SET_CONFIG, 1, p, 5, 0);
    CHECK(last_ack_result(&t) == SMA_R_BAD_VALUE && c.cfg.cutoff_c16 == 250 * 16, "a cut-off above 250 degC taken");
    sma_put_u32(p + 1, 200 * 16);
    send_cmd(&c, SMA_T_SET_CONFIG, 2, p, 5, 0);
    CHECK(last_ack_result(&t) == SMA_R_OK && c.cfg.cutoff_c16 == 200 * 16, "a lower cut-off refused");
    p[0] = SMA_P_WATCHDOG_MS;
    sma_put_u32(p + 1, 1001);
    send_cmd(&c, SMA_T_SET_CONFIG, 3, p, 5, 0);
    CHECK(last_ack_result(&t) == SMA_R_BAD_VALUE && c.cfg.watchdog_ms == 500, "a link watchdog above 1 s taken");
    sma_put_u32(p + 1, 1000);
    send_cmd(&c, SMA_T_SET_CONFIG, 4, p, 5, 0);
    CHECK(last_ack_result(&t) == SMA_R_OK && c.cfg.watchdog_ms == 1000, "a 1 s link watchdog refused");
    /* A config kept by an older firmware (300 degC, 5 s) is not used: the defaults are. */
    sma_config old;
    sma_config_defaults(&old);
    old.cutoff_c16 = 300 * 16;
    CHECK(!sma_config_valid(&old), "a 300 degC cut-off passes as valid");
    old.cutoff_c16 = 250 * 16;
    old.watchdog_ms = 5000;
    CHECK(!sma_config_valid(&old), "a 5 s watchdog passes as valid");
    sma_core_init(&c, &old, 0, tx_capture, &t);
    CHECK(c.cfg.watchdog_ms == 500, "an out-of-ceiling EEPROM config was used");
    /* PING, HELLO_REQ and GET_CONFIG take no payload: anything else is refused and feeds nothing. */
    uint8_t junk[2] = {1, 2};
    const uint8_t types[3] = {SMA_T_PING, SMA_T_HELLO_REQ, SMA_T_GET_CONFIG};
    for (int i = 0; i < 3; i++) {
        sma_core_init(&c, NULL, 0, tx_capture, &t);
        t.n = 0;
        send_cmd(&c, types[i], 7, junk, (uint8_t)(1 + i % 2), 100);
        sma_frame out[4];
        int k = tx_frames(&t, out, 4);
        CHECK(k == 1 && out[0].type == SMA_T_ACK && out[0].payload[0] == types[i] && out[0].payload[2] == SMA_R_BAD_LENGTH,
              "type %02x with a payload not refused", types[i]);
        CHECK(c.last_cmd_ms == 0, "type %02x with a payload fed the link watchdog", types[i]);
    }
    /* CLEAR_FAULT: no payload, or one byte of known flags. */
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    send_cmd(&c, SMA_T_CLEAR_FAULT, 1, junk, 2, 0);
    CHECK(last_ack_result(&t) == SMA_R_BAD_LENGTH && c.reset_seen, "CLEAR_FAULT with two bytes taken");
    uint8_t bad = 0x02;
    send_cmd(&c, SMA_T_CLEAR_FAULT, 2, &bad, 1, 0);
    CHECK(last_ack_result(&t) == SMA_R_BAD_VALUE && c.reset_seen, "CLEAR_FAULT with an unknown flag taken");
}

/* Uncommanded heating: a wire that heats with its duty at 0 latches, cuts the supply, and is released only by the
 * operator once it has cooled. */
/* What an idle host does: a PING (keeps the link, not the heaters), then the firmware's pass. */
static void tick(sma_core *c, uint32_t now) {
    send_cmd(c, SMA_T_PING, 1, NULL, 0, now);
    sma_core_update(c, now);
}

static void test_uncommanded_heat(void) {
    txbuf t = {.n = 0};
    sma_core c;
    sma_core_init(&c, NULL, 0, tx_capture, &t);
    clear_fault(&c, 0);
    uint32_t now = 0;
    for (; now <= 5000; now += 100) {
        temps(&c, 30 * 16, now);
        tick(&c, now);
    }
    CHECK(c.quiet_armed[1] && c.master_enable, "the watch did not arm after the settle time");
    /* Noise and a 4 degC rise: no fault. */
    sma_core_set_temp(&c, 1, 0, 1, 34 * 16, now);
    tick(&c, now);
    CHECK(!c.uncommanded_latched[1], "a 4 degC rise latched");
    /* A wire heated after a pulse keeps rising for a while after its duty went to 0: no fault during the settle. */
    send_duty(&c, 5000, 0, 0, 0, now);
    for (int i = 0; i < 20; i++, now += 100) {
        sma_core_set_temp(&c, 0, 0, 1, (int16_t)((30 + i) * 16), now);
        send_duty(&c, 5000, 0, 0, 0, now);
    }
    send_duty(&c, 0, 0, 0, 0, now);
    for (int i = 0; i < 30; i++, now += 100) {
        sma_core_set_temp(&c, 0, 0, 1, (int16_t)((50 + (i < 25 ? i / 2 : 12)) * 16), now); /* coasts up 12 degC */
        tick(&c, now);
    }
    CHECK(!c.uncommanded_latched[0], "heat still on its way after the pulse latched");
    /* A room that warms 0.4 degC a minute for half an hour: no fault. */
    for (int i = 0; i < 1800; i++, now += 1000) {
        temps(&c, (int16_t)(30 * 16 + i * 16 * 0.4 / 60), now);
        tick(&c, now);
    }
    CHECK(!c.uncommanded_latched[0] && !c.uncommanded_latched[2], "a warming room latched");
    int16_t room = (int16_t)(30 * 16 + 1800 * 16 * 0.4 / 60);
    /* A MOSFET stuck on wire 2: its reading climbs with its duty at 0. */
    int32_t detected_rise = -1;
    for (int i = 1; i <= 100 && detected_rise < 0; i++, now += 100) {
        temps(&c, room, now);
        sma_core_set_temp(&c, 2, 0, 1, (int16_t)(room + i * 16), now); /* 10 degC/s */
        tick(&c, now);
        if (c.uncommanded_latched[2])
            detected_rise = i;
    }
    CHECK(detected_rise > 0 && detected_rise <= 6, "a stuck MOSFET caught after %ld degC", (long)detected_rise);
    CHECK((c.ch_status[2] & SMA_CH_UNCOMMANDED) && (c.ch_status[2] & SMA_CH_HEATER_DISABLED) && !c.master_enable &&
              (c.status & SMA_ST_SUPPLY_OFF),
          "uncommanded heat not reported or the supply kept on: ch %02x st %02x", c.ch_status[2], c.status);
    send_duty(&c, 3000, 0, 0, 0, now);
    CHECK(c.applied_duty[0] == 0, "another wire heats with the supply cut");
    /* Released only by the operator's flag, and only once the wire is back near where it started. */
    clear_fault(&c, now);
    CHECK(c.uncommanded_latched[2], "a plain CLEAR_FAULT released uncommanded heat");
    release_latches(&c, now);
    CHECK(c.uncommanded_latched[2], "released while still hot");
    sma_core_set_temp(&c, 2, 0, 1, (int16_t)(room + 16), now);
    release_latches(&c, now);
    CHECK(!c.uncommanded_latched[2] && c.master_enable, "not released after cooling and the operator's release");
    send_duty(&c, 3000, 0, 0, 0, now);
    CHECK(c.applied_duty[0] == 3000, "no heat after the release");
    /* The link watchdog drops the master enable too. */
    for (uint32_t end = now + 600; now <= end; now += 10) {
        temps(&c, room, now);
        sma_core_update(&c, now);
    }
    CHECK(c.wd_tripped && !c.master_enable, "the watchdog left the supply on");
}

int main(int argc, char **argv) {
    const char *vectors = argc > 1 ? argv[1] : "test_vectors.json";
    test_vectors(vectors);
    test_fuzz_random_bytes();
    test_fuzz_corrupted_frames();
    test_boot_state();
    test_watchdog();
    test_cutoff();
    test_sensor_faults();
    test_telemetry_period_and_force();
    test_heat_permission();
    test_mcp_rules();
    test_hx711_checks();
    test_tx_admission();
    test_fresh_duty_only();
    test_ceilings_and_lengths();
    test_uncommanded_heat();
    printf("%d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
