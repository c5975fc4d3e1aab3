/* Serial protocol of the carmi sensor board: COBS framing, CRC-16/CCITT-FALSE, a stream
 * decoder that refuses and counts bad frames. No Arduino dependency: this file and
 * carmi_proto.cpp also build for the host test (firmware/host). */
#ifndef CARMI_PROTO_H
#define CARMI_PROTO_H

#include <stddef.h>
#include <stdint.h>

/* Little-endian field access, byte by byte so the host's endianness does not matter. */
static inline void carmi_put_u8(uint8_t *p, uint8_t v) { p[0] = v; }
static inline void carmi_put_i8(uint8_t *p, int8_t v) { p[0] = (uint8_t)v; }
static inline void carmi_put_u16(uint8_t *p, uint16_t v) {
  p[0] = (uint8_t)v;
  p[1] = (uint8_t)(v >> 8);
}
static inline void carmi_put_i16(uint8_t *p, int16_t v) { carmi_put_u16(p, (uint16_t)v); }
static inline void carmi_put_u32(uint8_t *p, uint32_t v) {
  carmi_put_u16(p, (uint16_t)v);
  carmi_put_u16(p + 2, (uint16_t)(v >> 16));
}
static inline void carmi_put_i32(uint8_t *p, int32_t v) { carmi_put_u32(p, (uint32_t)v); }
static inline uint8_t carmi_get_u8(const uint8_t *p) { return p[0]; }
static inline int8_t carmi_get_i8(const uint8_t *p) { return (int8_t)p[0]; }
static inline uint16_t carmi_get_u16(const uint8_t *p) {
  return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}
static inline int16_t carmi_get_i16(const uint8_t *p) { return (int16_t)carmi_get_u16(p); }
static inline uint32_t carmi_get_u32(const uint8_t *p) {
  return carmi_get_u16(p) | ((uint32_t)carmi_get_u16(p + 2) << 16);
}
static inline int32_t carmi_get_i32(const uint8_t *p) { return (int32_t)carmi_get_u32(p); }

#include "carmi_proto_gen.h"

uint16_t carmi_crc16(const uint8_t *data, size_t n, uint16_t crc);
/* Encoded bytes written to out (no delimiter); out needs n + n / 254 + 1 bytes. */
size_t carmi_cobs_encode(const uint8_t *in, size_t n, uint8_t *out);
/* Decoded length, or -1 if malformed. out needs n bytes. */
int carmi_cobs_decode(const uint8_t *in, size_t n, uint8_t *out);
/* A whole frame on the wire (with its 0x00) into out (CARMI_MAX_ENCODED + 1 bytes);
 * returns its length. */
size_t carmi_frame(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t n, uint8_t *out);

struct carmi_decoder {
  uint8_t buf[CARMI_MAX_ENCODED];
  uint8_t n;
  uint8_t overflow;
  uint8_t accept_dir; /* 0 = any, else CARMI_DIR_* */
  uint16_t dropped[CARMI_DROP_COUNT];
  uint16_t accepted;
  /* The last accepted frame, valid after carmi_decoder_push returned 1. */
  uint8_t type, seq, len;
  uint8_t payload[CARMI_MAX_ENCODED];
};

void carmi_decoder_init(struct carmi_decoder *d, uint8_t accept_dir);
/* Feed one byte; 1 when it completed a valid frame (in d->type, seq, payload, len). */
int carmi_decoder_push(struct carmi_decoder *d, uint8_t byte);
uint16_t carmi_dropped_total(const struct carmi_decoder *d);

#endif
