/* smatui serial link, protocol version 1: frame codec shared by the firmware and its host tests.
 *
 * Frame: 0xA5 0x5A TYPE SEQ LEN PAYLOAD[LEN] CRC_LO CRC_HI
 * CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over TYPE..PAYLOAD; all multi-byte fields little-endian.
 * See firmware/PROTOCOL.md. Plain C99: no AVR headers, so it compiles on the host too.
 */
#ifndef SMA_PROTO_H
#define SMA_PROTO_H

#include <stdint.h>
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SMA_PROTO_VERSION 3
#define SMA_SYNC0 0xA5
#define SMA_SYNC1 0x5A
#define SMA_HEADER_LEN 5 /* sync0 sync1 type seq len */
#define SMA_MAX_PAYLOAD 64
#define SMA_MAX_FRAME (SMA_HEADER_LEN + SMA_MAX_PAYLOAD + 2)

/* Host -> MCU */
#define SMA_T_HELLO_REQ 0x01
#define SMA_T_SET_DUTY 0x02
#define SMA_T_PING 0x03
#define SMA_T_SET_CONFIG 0x04
#define SMA_T_CLEAR_FAULT 0x05
#define SMA_T_GET_CONFIG 0x06
/* MCU -> host */
#define SMA_T_HELLO 0x81
#define SMA_T_ACK 0x82
#define SMA_T_CONFIG 0x83
#define SMA_T_TELEMETRY 0x84

/* ACK result codes */
#define SMA_R_OK 0
#define SMA_R_BAD_LENGTH 1
#define SMA_R_BAD_VALUE 2
#define SMA_R_UNKNOWN_TYPE 3
#define SMA_R_UNKNOWN_PARAM 4
#define SMA_R_OLD_SEQ 5 /* SET_DUTY with the SEQ of an earlier one (a replay): nothing changed */

/* SET_CONFIG parameters */
#define SMA_P_TELEM_PERIOD_MS 1
#define SMA_P_WATCHDOG_MS 2
#define SMA_P_CUTOFF_C16 3
#define SMA_P_STALE_MS 4
#define SMA_P_N_WIRES 5
#define SMA_P_HX_TARE 6
#define SMA_P_HX_SCALE 7 /* IEEE-754 float32 bits, newtons per count */

#define SMA_DUTY_FULL 10000u   /* duty 1.0 on the wire */
#define SMA_TEMP_INVALID INT16_MIN /* no reading yet */

uint16_t sma_crc16(uint16_t crc, const uint8_t *data, size_t n);

/* Writes a whole frame into out (room for SMA_MAX_FRAME bytes); returns its length, 0 if len is too long. */
uint8_t sma_encode(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out);

typedef struct {
    uint8_t type;
    uint8_t seq;
    uint8_t len;
    uint8_t payload[SMA_MAX_PAYLOAD];
} sma_frame;

/* Byte-at-a-time decoder that resyncs: on a bad length or CRC it drops one byte and rescans what it holds,
 * so a good frame right behind garbage is still found. */
typedef struct {
    uint8_t buf[SMA_MAX_FRAME];
    uint8_t n;
    uint16_t crc_errors;   /* complete candidates whose CRC failed */
    uint16_t junk_bytes;   /* bytes dropped while hunting for a frame */
} sma_decoder;

void sma_decoder_init(sma_decoder *d);
/* Feed one byte; returns 1 and fills *out when a valid frame is complete. After a resync the buffer can hold more
 * than one frame: call sma_decoder_next until it returns 0 to take the rest. */
int sma_decoder_push(sma_decoder *d, uint8_t byte, sma_frame *out);
int sma_decoder_next(sma_decoder *d, sma_frame *out);

/* Little-endian field helpers. */
static inline void sma_put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void sma_put_u32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
static inline uint16_t sma_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static inline uint32_t sma_get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

#ifdef __cplusplus
}
#endif
#endif
