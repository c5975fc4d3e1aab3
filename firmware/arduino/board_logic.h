/* The board's arithmetic, free of Arduino and of I/O so the host test checks it too. */
#ifndef CARMI_BOARD_LOGIC_H
#define CARMI_BOARD_LOGIC_H

#include <stdint.h>

#define CARMI_HEAD_LIMIT_CDEG 17000
#define CARMI_SERVO_CENTER_US 1500
#define CARMI_SERVO_US_PER_LIMIT 1000 /* pulse change for +-170 deg */

/* Echo pulse width (us) to range (mm): sound at 343 m/s, there and back; 0 = no echo
 * or farther than max_mm. */
uint16_t carmi_echo_to_mm(uint32_t width_us, uint16_t max_mm);
/* Clip a head target to +-limit; *clipped set to 1 if it had to be. */
int16_t carmi_clip_head(int16_t target_cdeg, uint8_t *clipped);
/* One head step: position in milli-centidegrees (1e-3 cdeg) moves toward the target by at
 * most rate * dt (the servo model: the commanded angle steps at the rate limit). */
int32_t carmi_head_step(int32_t pos_mcdeg, int16_t target_cdeg, uint16_t rate_cdeg_s,
                        uint16_t dt_ms);
/* Servo pulse width in half-microseconds (Timer1 ticks at prescaler 8, 16 MHz). */
uint16_t carmi_servo_ticks(int16_t angle_cdeg);
/* A commanded wheel speed within +-max_mm_s (the fastest wheel speed; what ODOM reports). */
int16_t carmi_clamp_wheel(int16_t mm_s, uint16_t max_mm_s);
/* PWM duty 0..255 for a wheel speed magnitude; full duty at max_mm_s. */
uint8_t carmi_wheel_duty(int16_t mm_s, uint16_t max_mm_s);
/* 1 once more than deadman_ms passed since the last valid drive command. */
uint8_t carmi_deadman_expired(uint32_t now_ms, uint32_t last_drive_ms, uint16_t deadman_ms);

#endif
