/* Host test of the board arithmetic, numbers checked by hand. */
#include <stdio.h>

#include "board_logic.h"

static int failures = 0, checks = 0;
#define CHECK(cond)                                            \
  do {                                                         \
    checks++;                                                  \
    if (!(cond)) {                                             \
      failures++;                                              \
      fprintf(stderr, "FAIL %s (line %d)\n", #cond, __LINE__); \
    }                                                          \
  } while (0)

int main(void) {
  /* 1 m: 2 * 1 / 343 s = 5831 us; 5831 * 343 / 2000 = 1000.0 mm */
  CHECK(carmi_echo_to_mm(5831, 4000) == 1000);
  CHECK(carmi_echo_to_mm(0, 4000) == 0);
  CHECK(carmi_echo_to_mm(23324, 4000) == 4000);
  CHECK(carmi_echo_to_mm(23330, 4000) == 0); /* 4001 mm: beyond max range */
  uint8_t clipped;
  CHECK(carmi_clip_head(18000, &clipped) == 17000 && clipped);
  CHECK(carmi_clip_head(-18000, &clipped) == -17000 && clipped);
  CHECK(carmi_clip_head(-9000, &clipped) == -9000 && !clipped);
  /* 30 deg/s for 10 ms = 0.3 deg = 30 cdeg = 30000 mcdeg */
  CHECK(carmi_head_step(0, 9000, 3000, 10) == 30000);
  CHECK(carmi_head_step(0, -9000, 3000, 10) == -30000);
  CHECK(carmi_head_step(8990000, 9000, 3000, 10) == 9000000); /* no overshoot */
  CHECK(carmi_head_step(5000, 9000, 0, 10) == 5000);            /* rate 0 holds */
  CHECK(carmi_servo_ticks(0) == 3000);       /* 1500 us */
  CHECK(carmi_servo_ticks(17000) == 5000);   /* 2500 us */
  CHECK(carmi_servo_ticks(-17000) == 1000);  /* 500 us */
  CHECK(carmi_servo_ticks(8500) == 4000);    /* 2000 us */
  CHECK(carmi_wheel_duty(500, 1000) == 127);
  CHECK(carmi_wheel_duty(-1000, 1000) == 255);
  CHECK(carmi_wheel_duty(3000, 1000) == 255);
  CHECK(carmi_wheel_duty(0, 1000) == 0);
  CHECK(carmi_clamp_wheel(5000, 1000) == 1000);
  CHECK(carmi_clamp_wheel(-32768, 1000) == -1000);
  CHECK(carmi_clamp_wheel(-999, 1000) == -999);
  CHECK(carmi_clamp_wheel(0, 0) == 0);
  CHECK(carmi_clamp_wheel(-32768, 65535) == -32767); /* the limit itself fits an i16 */
  CHECK(carmi_clamp_wheel(32767, 65535) == 32767);
  CHECK(!carmi_deadman_expired(1250, 1000, 250));
  CHECK(carmi_deadman_expired(1251, 1000, 250));
  CHECK(!carmi_deadman_expired(5, 0xFFFFFFF0UL, 250)); /* across the millis() wrap */
  printf("%d passed, %d failed\n", checks - failures, failures);
  return failures ? 1 : 0;
}
