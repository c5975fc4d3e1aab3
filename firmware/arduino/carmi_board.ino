/* carmi sensor board, Arduino Mega 2560: ultrasonic ring, turntable servo, drive motors,
 * deadman stop and watchdog, over the COBS serial protocol of schemas/serial_protocol.json.
 * Pins: see "board" in that file. Build: make -f firmware/firmware.mk build */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>

#include "board_logic.h"
#include "carmi_proto.h"

#define FW_MAJOR 1
#define FW_MINOR 0
#define HEAD_DT_MS 10
#define TRIGGER_US 10
#define PIN_SERVO 11
#define PIN_LEFT_PWM 5
#define PIN_LEFT_DIR 7
#define PIN_RIGHT_PWM 6
#define PIN_RIGHT_DIR 8
#define PIN_ENC_LEFT 2
#define PIN_ENC_RIGHT 3

/* Saved before anything can clear it (the watchdog flag must be read early). */
uint8_t mcusr_saved __attribute__((section(".noinit")));
void save_mcusr(void) __attribute__((naked, used, section(".init3")));
void save_mcusr(void) {
  mcusr_saved = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

struct config {
  uint16_t deadman_ms, slot_ms, max_range_mm, state_ms, heartbeat_ms, max_wheel_mm_s;
};
static struct config cfg = {250, 25, 4000, 50, 500, 1000};

static struct carmi_decoder rx;
static uint8_t tx_seq = 0;
static uint16_t active_faults = 0;

/* Echo capture, written by the pin-change interrupt. */
static volatile uint32_t echo_rise_us[8];
static volatile uint32_t echo_width_us[8];
static volatile uint8_t echo_rose = 0, echo_done = 0, echo_last = 0;
static uint16_t ranges_mm[8];
static uint8_t slot = 0;
static uint32_t slot_start_ms = 0;

static int32_t head_pos_mcdeg = 0;
static int16_t head_target_cdeg = 0, head_rate_now = 0;
static uint16_t head_rate_limit = 0;
static uint16_t servo_ticks_now = 0;

static int16_t wheel_mm_s[2] = {0, 0};
static volatile int32_t enc_ticks[2] = {0, 0};
static uint8_t motors_on = 0;
static uint32_t last_drive_ms = 0;
static uint32_t last_head_ms = 0, last_state_ms = 0, last_heartbeat_ms = 0;
static uint16_t rx_dropped_at_heartbeat = 0;

static void send(uint8_t type, const uint8_t *payload, uint8_t n) {
  uint8_t out[CARMI_MAX_ENCODED + 1];
  size_t len = carmi_frame(type, tx_seq++, payload, n, out);
  Serial.write(out, len);
}

static void raise_faults(uint16_t bits) {
  uint16_t rising = bits & ~active_faults;
  active_faults |= bits;
  if (!rising) return;
  struct carmi_fault f = {rising, active_faults, millis()};
  uint8_t p[CARMI_LEN_FAULT];
  carmi_pack_fault(&f, p);
  send(CARMI_MSG_FAULT, p, sizeof p);
}

/* ---- motors ---- */
static void apply_wheel(uint8_t pwm_pin, uint8_t dir_pin, int16_t mm_s) {
  digitalWrite(dir_pin, mm_s >= 0 ? HIGH : LOW);
  analogWrite(pwm_pin, carmi_wheel_duty(mm_s, cfg.max_wheel_mm_s));
}

static void set_wheels(int16_t left, int16_t right) {
  /* a DRIVE beyond the motors' top speed is held to it, and ODOM reports what was held */
  left = carmi_clamp_wheel(left, cfg.max_wheel_mm_s);
  right = carmi_clamp_wheel(right, cfg.max_wheel_mm_s);
  wheel_mm_s[0] = left;
  wheel_mm_s[1] = right;
  apply_wheel(PIN_LEFT_PWM, PIN_LEFT_DIR, left);
  apply_wheel(PIN_RIGHT_PWM, PIN_RIGHT_DIR, right);
}

static void motors_off(uint16_t fault) {
  set_wheels(0, 0);
  motors_on = 0;
  raise_faults(fault);
}

static void enc_left_isr(void) { enc_ticks[0] += wheel_mm_s[0] >= 0 ? 1 : -1; }
static void enc_right_isr(void) { enc_ticks[1] += wheel_mm_s[1] >= 0 ? 1 : -1; }

/* ---- turntable servo on Timer1 (no Servo library in the Debian core) ---- */
/* Fast PWM holds the pin high from BOTTOM through the compare match: OCR1A + 1 ticks
   (datasheet: duty = (OCR1A + 1) / (TOP + 1)). Writing the pulse length itself made every
   pulse 0.5 us long, a 0.085 deg head offset that flipped uniform-clear's verdict. */
static uint16_t servo_ocr(uint16_t pulse_ticks) { return pulse_ticks - 1; }

static void servo_write_ticks(uint16_t ticks) {
  if (ticks == servo_ticks_now) return;
  servo_ticks_now = ticks;
  OCR1A = servo_ocr(ticks);
#ifdef CARMI_SIMAVR
  /* simavr 1.6 takes a new OCR1A only when the clock restarts (fixed upstream). */
  uint8_t b = TCCR1B;
  TCCR1B = 0;
  TCCR1B = b;
#endif
}

static void servo_begin(void) {
  pinMode(PIN_SERVO, OUTPUT);
  TCCR1B = 0;
  TCCR1A = _BV(COM1A1) | _BV(WGM11); /* fast PWM, TOP = ICR1 (mode 14) */
  ICR1 = 39999;                      /* 20 ms at 0.5 us; set before the clock (simavr 1.6) */
  servo_ticks_now = carmi_servo_ticks(0);
  OCR1A = servo_ocr(servo_ticks_now);
  TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11); /* prescaler 8 */
}

static void head_update(uint32_t now) {
  if ((uint32_t)(now - last_head_ms) < HEAD_DT_MS) return;
  uint16_t dt = (uint16_t)(now - last_head_ms);
  last_head_ms = now;
  int32_t next = carmi_head_step(head_pos_mcdeg, head_target_cdeg, head_rate_limit, dt);
  head_rate_now = (int16_t)((next - head_pos_mcdeg) / (int32_t)dt);
  head_pos_mcdeg = next;
  servo_write_ticks(carmi_servo_ticks((int16_t)(head_pos_mcdeg / 1000)));
}

/* ---- ultrasonic ring: opposite pairs fired together ---- */
ISR(PCINT2_vect) {
  uint32_t now = micros();
  uint8_t pins = PINK, changed = pins ^ echo_last;
  echo_last = pins;
  for (uint8_t i = 0; i < 8; i++) {
    uint8_t bit = 1 << i;
    if (!(changed & bit)) continue;
    if (pins & bit) {
      echo_rise_us[i] = now;
      echo_rose |= bit;
    } else if (echo_rose & bit) {
      echo_width_us[i] = now - echo_rise_us[i];
      echo_done |= bit;
    }
  }
}

static void fire_pair(uint8_t s) {
  uint8_t bits = (1 << s) | (1 << (s + 4));
  noInterrupts();
  echo_rose &= ~bits;
  echo_done &= ~bits;
  interrupts();
  PORTA |= bits;
  delayMicroseconds(TRIGGER_US);
  PORTA &= ~bits;
}

static uint16_t pair_range(uint8_t i) {
  noInterrupts();
  uint32_t w = (echo_done & (1 << i)) ? echo_width_us[i] : 0;
  interrupts();
  return carmi_echo_to_mm(w, cfg.max_range_mm);
}

static void send_ranges(uint32_t now) {
  struct carmi_ranges r;
  for (uint8_t i = 0; i < 8; i++) r.ranges_mm[i] = ranges_mm[i];
  r.board_ms = now;
  uint8_t p[CARMI_LEN_RANGES];
  carmi_pack_ranges(&r, p);
  send(CARMI_MSG_RANGES, p, sizeof p);
}

static void ranging_update(uint32_t now) {
  if ((uint32_t)(now - slot_start_ms) < cfg.slot_ms) return;
  ranges_mm[slot] = pair_range(slot);
  ranges_mm[slot + 4] = pair_range(slot + 4);
  if (++slot == 4) {
    slot = 0;
    send_ranges(now);
  }
  slot_start_ms = now;
  fire_pair(slot);
}

/* ---- periodic reports ---- */
static void send_state(uint32_t now) {
  struct carmi_head h = {(int16_t)(head_pos_mcdeg / 1000), head_target_cdeg, head_rate_now, now};
  uint8_t p[CARMI_LEN_ODOM];
  carmi_pack_head(&h, p);
  send(CARMI_MSG_HEAD, p, CARMI_LEN_HEAD);
  struct carmi_odom o;
  noInterrupts();
  o.left_ticks = enc_ticks[0];
  o.right_ticks = enc_ticks[1];
  interrupts();
  o.left_mm_s = wheel_mm_s[0];
  o.right_mm_s = wheel_mm_s[1];
  o.board_ms = now;
  carmi_pack_odom(&o, p);
  send(CARMI_MSG_ODOM, p, CARMI_LEN_ODOM);
}

static void send_heartbeat(uint32_t now) {
  uint16_t dropped = carmi_dropped_total(&rx);
  if (dropped != rx_dropped_at_heartbeat) raise_faults(CARMI_FAULT_RX_ERRORS);
  else active_faults &= ~CARMI_FAULT_RX_ERRORS;
  rx_dropped_at_heartbeat = dropped;
  struct carmi_heartbeat hb = {active_faults, rx.accepted, dropped, now};
  uint8_t p[CARMI_LEN_HEARTBEAT];
  carmi_pack_heartbeat(&hb, p);
  send(CARMI_MSG_HEARTBEAT, p, sizeof p);
}

static void periodic(uint32_t now) {
  if ((uint32_t)(now - last_state_ms) >= cfg.state_ms) {
    last_state_ms = now;
    send_state(now);
  }
  if ((uint32_t)(now - last_heartbeat_ms) >= cfg.heartbeat_ms) {
    last_heartbeat_ms = now;
    send_heartbeat(now);
  }
  if (motors_on && carmi_deadman_expired(now, last_drive_ms, cfg.deadman_ms))
    motors_off(CARMI_FAULT_DEADMAN);
}

/* ---- commands ---- */
static void on_drive(const uint8_t *p) {
  struct carmi_drive d;
  carmi_unpack_drive(p, &d);
  active_faults &= ~(CARMI_FAULT_DEADMAN | CARMI_FAULT_STOP);
  last_drive_ms = millis();
  motors_on = 1;
  set_wheels(d.left_mm_s, d.right_mm_s);
}

static void on_turntable(const uint8_t *p) {
  struct carmi_turntable t;
  carmi_unpack_turntable(p, &t);
  uint8_t clipped;
  head_target_cdeg = carmi_clip_head(t.target_cdeg, &clipped);
  head_rate_limit = t.rate_cdeg_s;
  if (clipped) raise_faults(CARMI_FAULT_HEAD_LIMIT);
  else active_faults &= ~CARMI_FAULT_HEAD_LIMIT;
}

static void keep_or_set(uint16_t *field, uint16_t v) {
  if (v) *field = v;
}

static void on_config(const uint8_t *p) {
  struct carmi_config c;
  carmi_unpack_config(p, &c);
  keep_or_set(&cfg.deadman_ms, c.deadman_ms);
  keep_or_set(&cfg.slot_ms, c.slot_ms);
  keep_or_set(&cfg.max_range_mm, c.max_range_mm);
  keep_or_set(&cfg.state_ms, c.state_ms);
  keep_or_set(&cfg.heartbeat_ms, c.heartbeat_ms);
  keep_or_set(&cfg.max_wheel_mm_s, c.max_wheel_mm_s);
}

static void dispatch(void) {
  switch (rx.type) {
  case CARMI_MSG_DRIVE: on_drive(rx.payload); break;
  case CARMI_MSG_TURNTABLE: on_turntable(rx.payload); break;
  case CARMI_MSG_CONFIG: on_config(rx.payload); break;
  case CARMI_MSG_STOP: motors_off(CARMI_FAULT_STOP); break;
  }
}

static uint8_t reset_cause(void) {
  uint8_t c = 0;
  if (mcusr_saved & _BV(PORF)) c |= CARMI_RESET_POWER_ON;
  if (mcusr_saved & _BV(EXTRF)) c |= CARMI_RESET_EXTERNAL;
  if (mcusr_saved & _BV(BORF)) c |= CARMI_RESET_BROWN_OUT;
  if (mcusr_saved & _BV(WDRF)) c |= CARMI_RESET_WATCHDOG;
  return c;
}

static void send_hello(void) {
  struct carmi_hello h = {CARMI_PROTO_VERSION, FW_MAJOR, FW_MINOR, CARMI_BOARD_ARDUINO_MEGA,
                          reset_cause(), millis()};
  uint8_t p[CARMI_LEN_HELLO];
  carmi_pack_hello(&h, p);
  send(CARMI_MSG_HELLO, p, sizeof p);
}

void setup() {
  Serial.begin(CARMI_BAUD);
  carmi_decoder_init(&rx, CARMI_DIR_PC_TO_BOARD);
  DDRA = 0xFF; /* triggers D22..D29 */
  PORTA = 0;
  DDRK = 0; /* echoes A8..A15 */
  PCMSK2 = 0xFF;
  PCICR |= _BV(PCIE2);
  pinMode(PIN_LEFT_DIR, OUTPUT);
  pinMode(PIN_RIGHT_DIR, OUTPUT);
  pinMode(PIN_ENC_LEFT, INPUT_PULLUP);
  pinMode(PIN_ENC_RIGHT, INPUT_PULLUP);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_LEFT), enc_left_isr, RISING);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_RIGHT), enc_right_isr, RISING);
  set_wheels(0, 0);
  servo_begin();
  active_faults = CARMI_FAULT_DEADMAN; /* motors held off until the first DRIVE */
  send_hello();
  if (mcusr_saved & _BV(WDRF)) raise_faults(CARMI_FAULT_WATCHDOG_RESET);
  wdt_enable(WDTO_500MS);
  slot_start_ms = last_head_ms = millis();
  fire_pair(slot);
}

void loop() {
  wdt_reset();
  while (Serial.available() > 0) {
    if (carmi_decoder_push(&rx, (uint8_t)Serial.read())) dispatch();
  }
  uint32_t now = millis();
  ranging_update(now);
  head_update(now);
  periodic(now);
}
