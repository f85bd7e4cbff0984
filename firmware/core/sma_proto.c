/* Frame codec of the smatui serial link (see sma_proto.h and PROTOCOL.md). */
#include "sma_proto.h"

#include <string.h>

#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t sma_crc16(uint16_t crc, const uint8_t *data, size_t n) {
    /* CRC-16/CCITT-FALSE: the same polynomial as avr-libc's _crc_xmodem_update and Python's binascii.crc_hqx. */
    for (size_t i = 0; i < n; i++) {
#ifdef __AVR__
        crc = _crc_xmodem_update(crc, data[i]);
#else
        crc ^= (uint16_t)data[i] << 8;
        for (uint8_t b = 0; b < 8; b++)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
#endif
    }
    return crc;
}

uint8_t sma_encode(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out) {
    if (len > SMA_MAX_PAYLOAD)
        return 0;
    out[0] = SMA_SYNC0;
    out[1] = SMA_SYNC1;
    out[2] = type;
    out[3] = seq;
    out[4] = len;
    if (len)
        memcpy(out + SMA_HEADER_LEN, payload, len);
    uint16_t crc = sma_crc16(0xFFFFu, out + 2, (size_t)3 + len);
    sma_put_u16(out + SMA_HEADER_LEN + len, crc);
    return (uint8_t)(SMA_HEADER_LEN + len + 2);
}

void sma_decoder_init(sma_decoder *d) { memset(d, 0, sizeof(*d)); }

static void drop(sma_decoder *d, uint8_t k) {
    memmove(d->buf, d->buf + k, (size_t)(d->n - k));
    d->n = (uint8_t)(d->n - k);
}

/* Scan what the buffer holds: 1 and *out when a valid frame starts at its head. */
static int scan(sma_decoder *d, sma_frame *out) {
    for (;;) {
        if (d->n == 0)
            return 0;
        if (d->buf[0] != SMA_SYNC0) {
            drop(d, 1);
            d->junk_bytes++;
            continue;
        }
        if (d->n < 2)
            return 0;
        if (d->buf[1] != SMA_SYNC1) {
            drop(d, 1);
            d->junk_bytes++;
            continue;
        }
        if (d->n < SMA_HEADER_LEN)
            return 0;
        uint8_t len = d->buf[4];
        if (len > SMA_MAX_PAYLOAD) {
            drop(d, 1);
            d->junk_bytes++;
            continue;
        }
        uint8_t total = (uint8_t)(SMA_HEADER_LEN + len + 2);
        if (d->n < total)
            return 0;
        uint16_t want = sma_get_u16(d->buf + SMA_HEADER_LEN + len);
        if (sma_crc16(0xFFFFu, d->buf + 2, (size_t)3 + len) != want) {
            d->crc_errors++;
            drop(d, 1);
            d->junk_bytes++;
            continue;
        }
        out->type = d->buf[2];
        out->seq = d->buf[3];
        out->len = len;
        memcpy(out->payload, d->buf + SMA_HEADER_LEN, len);
        drop(d, total);
        return 1;
    }
}

int sma_decoder_push(sma_decoder *d, uint8_t byte, sma_frame *out) {
    /* scan() leaves at most SMA_MAX_FRAME-1 bytes behind, so there is always room for one more. */
    d->buf[d->n++] = byte;
    return scan(d, out);
}

int sma_decoder_next(sma_decoder *d, sma_frame *out) { return scan(d, out); }
