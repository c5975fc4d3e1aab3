#include "board_logic.h"

uint16_t carmi_echo_to_mm(uint32_t width_us, uint16_t max_mm) {
  uint32_t mm = width_us * 343UL / 2000UL;
  return (width_us == 0 || mm > max_mm) ? 0 : (uint16_t)mm;
}

int16_t carmi_clip_head(int16_t target_cdeg, uint8_t *clipped) {
  *clipped = 1;
  if (target_cdeg > CARMI_HEAD_LIMIT_CDEG) return CARMI_HEAD_LIMIT_CDEG;
  if (target_cdeg < -CARMI_HEAD_LIMIT_CDEG) return -CARMI_HEAD_LIMIT_CDEG;
  *clipped = 0;
  return target_cdeg;
}

int32_t carmi_head_step(int32_t pos_mcdeg, int16_t target_cdeg, uint16_t rate_cdeg_s,
                        uint16_t dt_ms) {
  int32_t target = (int32_t)target_cdeg * 1000L;
  int32_t step = (int32_t)rate_cdeg_s * (int32_t)dt_ms; /* cdeg/s * ms = 1e-3 cdeg */
  if (target > pos_mcdeg) return (target - pos_mcdeg > step) ? pos_mcdeg + step : target;
  return (pos_mcdeg - target > step) ? pos_mcdeg - step : target;
}

uint16_t carmi_servo_ticks(int16_t angle_cdeg) {
  int32_t half_us = 2L * CARMI_SERVO_CENTER_US +
                    (int32_t)angle_cdeg * 2L * CARMI_SERVO_US_PER_LIMIT / CARMI_HEAD_LIMIT_CDEG;
  return (uint16_t)half_us;
}

int16_t carmi_clamp_wheel(int16_t mm_s, uint16_t max_mm_s) {
  int32_t limit = max_mm_s > 32767 ? 32767 : (int32_t)max_mm_s;
  if (mm_s > limit) return (int16_t)limit;
  if (mm_s < -limit) return (int16_t)-limit;
  return mm_s;
}

uint8_t carmi_wheel_duty(int16_t mm_s, uint16_t max_mm_s) {
  uint32_t mag = (uint32_t)(mm_s < 0 ? -(int32_t)mm_s : mm_s);
  if (max_mm_s == 0) return 0;
  uint32_t duty = mag * 255UL / max_mm_s;
  return duty > 255 ? 255 : (uint8_t)duty;
}

uint8_t carmi_deadman_expired(uint32_t now_ms, uint32_t last_drive_ms, uint16_t deadman_ms) {
  return (uint32_t)(now_ms - last_drive_ms) > deadman_ms;
}
