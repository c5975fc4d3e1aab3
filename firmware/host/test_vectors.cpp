/* Host test of the firmware's protocol code against schemas/serial_vectors.json
 * (through the header firmware/tools/gen_proto.py --host-vectors makes from it). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "carmi_proto.h"

static int failures = 0, checks = 0;
#define CHECK(cond, what)                                   \
  do {                                                      \
    checks++;                                               \
    if (!(cond)) {                                          \
      failures++;                                           \
      fprintf(stderr, "FAIL %s (%s:%d)\n", what, __FILE__, __LINE__); \
    }                                                       \
  } while (0)

#include "vectors_gen.h"

static size_t from_hex(const char *hex, uint8_t *out) {
  size_t n = strlen(hex) / 2;
  for (size_t i = 0; i < n; i++) {
    unsigned v;
    sscanf(hex + 2 * i, "%2x", &v);
    out[i] = (uint8_t)v;
  }
  return n;
}

static void cobs_vectors(void) {
  static uint8_t raw[512], enc[512], out[512];
  for (size_t i = 0; i < sizeof COBS_VECTORS / sizeof COBS_VECTORS[0]; i++) {
    size_t nr = from_hex(COBS_VECTORS[i].raw, raw), ne = from_hex(COBS_VECTORS[i].enc, enc);
    size_t n = carmi_cobs_encode(raw, nr, out);
    CHECK(n == ne && memcmp(out, enc, n) == 0, "cobs encode");
    int m = carmi_cobs_decode(enc, ne, out);
    CHECK(m == (int)nr && memcmp(out, raw, nr) == 0, "cobs decode");
  }
}

static void crc_vectors(void) {
  for (size_t i = 0; i < sizeof CRC_VECTORS / sizeof CRC_VECTORS[0]; i++) {
    const char *s = CRC_VECTORS[i].ascii;
    CHECK(carmi_crc16((const uint8_t *)s, strlen(s), 0xFFFF) == CRC_VECTORS[i].crc, "crc");
  }
}

int main(void) {
  crc_vectors();
  cobs_vectors();
  run_generated();
  printf("host protocol test: %d frame vectors, %d stream vectors, %d checks\n",
         N_FRAME_VECTORS, N_STREAM_VECTORS, checks);
  printf("%d passed, %d failed\n", checks - failures, failures);
  return failures ? 1 : 0;
}
