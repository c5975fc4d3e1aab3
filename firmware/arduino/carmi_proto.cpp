#include "carmi_proto.h"

#include <string.h>

uint16_t carmi_crc16(const uint8_t *data, size_t n, uint16_t crc) {
  for (size_t i = 0; i < n; i++) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t b = 0; b < 8; b++)
      crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}

size_t carmi_cobs_encode(const uint8_t *in, size_t n, uint8_t *out) {
  size_t code_at = 0, o = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < n; i++) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = o++;
      code = 1;
      continue;
    }
    out[o++] = in[i];
    /* A full block of 254 starts a new one only if data follows (canonical COBS). */
    if (++code == 0xFF && i + 1 < n) {
      out[code_at] = code;
      code_at = o++;
      code = 1;
    }
  }
  out[code_at] = code;
  return o;
}

int carmi_cobs_decode(const uint8_t *in, size_t n, uint8_t *out) {
  size_t i = 0, o = 0;
  while (i < n) {
    uint8_t code = in[i];
    if (code == 0 || i + code > n) return -1;
    for (uint8_t k = 1; k < code; k++) {
      if (in[i + k] == 0) return -1;
      out[o++] = in[i + k];
    }
    i += code;
    if (code != 0xFF && i < n) out[o++] = 0;
  }
  return (int)o;
}

size_t carmi_frame(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t n, uint8_t *out) {
  uint8_t raw[CARMI_MAX_ENCODED];
  raw[0] = type;
  raw[1] = seq;
  memcpy(raw + 2, payload, n);
  carmi_put_u16(raw + 2 + n, carmi_crc16(raw, 2u + n, 0xFFFF));
  size_t len = carmi_cobs_encode(raw, 4u + n, out);
  out[len] = 0;
  return len + 1;
}

void carmi_decoder_init(struct carmi_decoder *d, uint8_t accept_dir) {
  memset(d, 0, sizeof *d);
  d->accept_dir = accept_dir;
}

uint16_t carmi_dropped_total(const struct carmi_decoder *d) {
  uint16_t t = 0;
  for (uint8_t r = 0; r < CARMI_DROP_COUNT; r++) t += d->dropped[r];
  return t;
}

/* Validate d->buf[0..n); -1 if accepted, else the drop reason. */
static int carmi_check_frame(struct carmi_decoder *d) {
  uint8_t raw[CARMI_MAX_ENCODED];
  int len = carmi_cobs_decode(d->buf, d->n, raw);
  if (len < 0) return CARMI_DROP_COBS;
  if (len < 4) return CARMI_DROP_SHORT;
  uint16_t crc = carmi_get_u16(raw + len - 2);
  if (carmi_crc16(raw, (size_t)len - 2, 0xFFFF) != crc) return CARMI_DROP_CRC;
  uint8_t dir;
  int want = carmi_type_info(raw[0], &dir);
  if (want < 0 || (d->accept_dir && dir != d->accept_dir)) return CARMI_DROP_TYPE;
  if (want != len - 4) return CARMI_DROP_LENGTH;
  d->type = raw[0];
  d->seq = raw[1];
  d->len = (uint8_t)want;
  memcpy(d->payload, raw + 2, (size_t)want);
  return -1;
}

int carmi_decoder_push(struct carmi_decoder *d, uint8_t byte) {
  if (byte != 0) {
    if (d->n < CARMI_MAX_ENCODED) d->buf[d->n++] = byte;
    else d->overflow = 1; /* discard until the delimiter */
    return 0;
  }
  uint8_t n = d->n, overflow = d->overflow;
  d->n = 0;
  d->overflow = 0;
  if (overflow) {
    d->dropped[CARMI_DROP_OVERSIZE]++;
    return 0;
  }
  if (n == 0) return 0; /* empty frame: a resync delimiter */
  d->n = n;
  int reason = carmi_check_frame(d);
  d->n = 0;
  if (reason >= 0) {
    d->dropped[reason]++;
    return 0;
  }
  d->accepted++;
  return 1;
}
