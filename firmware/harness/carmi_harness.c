/* simavr harness for the carmi sensor board (ATmega2560 firmware).
 *
 * carmi_harness [--lockstep] [--fast] FIRMWARE.elf
 *   Makes its own pty for UART0 and prints "PTY <path>" (so several can run at once).
 *   stdin commands:  R d0 .. d7   echo distances in mm (0 = no echo)
 *                    E l r        l and r pulses on the wheel encoder pins (50 us high/low)
 *                    S <us>       run that long (lock-step mode), then print "OK ..."
 *                    X            reset the MCU          Q  quit
 *   stdout: "SERVO us=<pulse>", "MOTOR <left|right> duty=<0..255> dir=<0|1>" on change,
 *           "OK t_us=.. servo_us=.. left_duty=.. left_dir=.. right_duty=.. right_dir=.. wdtcsr=.."
 *           (wdtcsr: the MCU's watchdog control register, to check the watchdog is on).
 * Free-running (no --lockstep), the MCU runs at real time (--fast: as fast as it can). */
#define _GNU_SOURCE
#include <fcntl.h>
#include <poll.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define ECHO_LATENCY_US 100 /* trigger end -> echo start, as an HC-SR04 roughly does */
#define PWM_WINDOW_US 20000 /* duty measured over this window */
#define RXQ 4096

static avr_t *avr;
static int pty_fd = -1, pty_slave = -1, lockstep = 0, fast = 0;
static unsigned dist_mm[8];
static uint8_t rxq[RXQ];
static unsigned rxq_head = 0, rxq_tail = 0, uart_xoff = 0;

/* tccr/ocr: Timer3/Timer4 registers of the PWM pin. simavr 1.6 does not drive OC3A/OC4A
 * pins, so while the compare output is on (COMnA1) the duty is read from OCRnA (8-bit
 * phase-correct PWM as analogWrite sets it); otherwise from the pin level over the window. */
struct pwm {
  const char *name;
  uint16_t tccr, ocr;
  int level, dir, duty, reported_duty, reported_dir, edges;
  avr_cycle_count_t since, high;
};
static struct pwm motors[2] = {{"left", 0x90, 0x98, 0, 0, 0, -1, -1, 0, 0, 0},
                               {"right", 0xA0, 0xA8, 0, 0, 0, -1, -1, 0, 0, 0}};
static avr_cycle_count_t servo_rise = 0, window_start = 0;
static double servo_us = 0, servo_reported = -1;

static avr_cycle_count_t us_to_cycles(double us) { return (avr_cycle_count_t)(us * avr->frequency / 1e6); }
static double cycles_to_us(avr_cycle_count_t c) { return c * 1e6 / avr->frequency; }

/* ---- UART0 <-> pty ---- */
static void uart_pump(void) {
  while (!uart_xoff && rxq_tail != rxq_head) {
    uint8_t b = rxq[rxq_tail];
    rxq_tail = (rxq_tail + 1) % RXQ;
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT), b);
  }
}
static void on_xon(struct avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; uart_xoff = 0; uart_pump(); }
static void on_xoff(struct avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; uart_xoff = 1; }
static void on_uart_out(struct avr_irq_t *irq, uint32_t v, void *p) {
  (void)irq; (void)p;
  uint8_t b = (uint8_t)v;
  if (write(pty_fd, &b, 1) != 1) { /* nobody reading: dropped, as on a real line */ }
}
static void pty_read(void) {
  uint8_t buf[256];
  ssize_t n = read(pty_fd, buf, sizeof buf);
  for (ssize_t i = 0; i < n; i++) {
    unsigned next = (rxq_head + 1) % RXQ;
    if (next == rxq_tail) break;
    rxq[rxq_head] = buf[i];
    rxq_head = next;
  }
  uart_pump();
}
static void open_pty(void) {
  pty_fd = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (pty_fd < 0 || grantpt(pty_fd) || unlockpt(pty_fd)) { perror("pty"); exit(1); }
  pty_slave = open(ptsname(pty_fd), O_RDWR | O_NOCTTY); /* held open: no hang-up between clients */
  struct termios t;
  tcgetattr(pty_slave, &t);
  cfmakeraw(&t);
  tcsetattr(pty_slave, TCSANOW, &t);
  printf("PTY %s\n", ptsname(pty_fd));
}

/* ---- ultrasonic: trigger falling edge -> echo pulse for the distance ---- */
/* simavr 1.6 has no pin-change interrupt on port K of the ATmega2560: the harness raises
 * PCINT2 itself (vector 11, enable PCICR.PCIE2, flag PCIFR.PCIF2, mask PCMSK2). */
static avr_int_vector_t pcint2 = {.vector = 11, .enable = AVR_IO_REGBIT(0x68, 2),
                                  .raised = AVR_IO_REGBIT(0x3B, 2)};
static void set_echo(avr_t *a, int i, int level) {
  avr_raise_irq(avr_io_getirq(a, AVR_IOCTL_IOPORT_GETIRQ('K'), i), level);
  if (a->data[0x6D] & (1 << i)) avr_raise_interrupt(a, &pcint2);
}
static avr_cycle_count_t echo_fall(avr_t *a, avr_cycle_count_t when, void *param) {
  set_echo(a, (int)(intptr_t)param, 0);
  (void)when;
  return 0;
}
static avr_cycle_count_t echo_rise(avr_t *a, avr_cycle_count_t when, void *param) {
  int i = (int)(intptr_t)param;
  set_echo(a, i, 1);
  avr_cycle_timer_register(a, us_to_cycles(dist_mm[i] * 2000.0 / 343.0), echo_fall, param);
  (void)when;
  return 0;
}
static void on_trigger(struct avr_irq_t *irq, uint32_t v, void *param) {
  int i = (int)(intptr_t)param;
  if (irq->value && !v && dist_mm[i]) /* falling edge of the trigger pulse */
    avr_cycle_timer_register(avr, us_to_cycles(ECHO_LATENCY_US), echo_rise, param);
}

/* ---- wheel encoders: "E left right" queues that many pulses on D2 (PE4) / D3 (PE5) ---- */
/* Open-collector encoders on pull-ups: idle high, a pulse is low then high again (the
 * rising edge is the one counted). */
#define ENC_HALF_US 50
static unsigned enc_pending[2];
static int enc_level[2] = {1, 1};
static avr_cycle_count_t enc_tick(avr_t *a, avr_cycle_count_t when, void *param) {
  int side = (int)(intptr_t)param;
  enc_level[side] = !enc_level[side];
  avr_raise_irq(avr_io_getirq(a, AVR_IOCTL_IOPORT_GETIRQ('E'), 4 + side), enc_level[side]);
  if (enc_level[side] && --enc_pending[side] == 0) return 0;
  return when + us_to_cycles(ENC_HALF_US);
}
static void queue_encoder(int side, unsigned n) {
  if (!n) return;
  int idle = enc_pending[side] == 0;
  enc_pending[side] += n;
  /* the two wheels out of phase: simultaneous INT4/INT5 edges lost one in simavr 1.6 */
  if (idle) avr_cycle_timer_register(avr, us_to_cycles(ENC_HALF_US + 25 * side), enc_tick, (void *)(intptr_t)side);
}

/* ---- servo pulse and motor PWM/direction ---- */
static void on_servo(struct avr_irq_t *irq, uint32_t v, void *p) {
  (void)p;
  if (v && !irq->value) servo_rise = avr->cycle;
  if (!v && irq->value && servo_rise) servo_us = cycles_to_us(avr->cycle - servo_rise);
}
static void on_pwm(struct avr_irq_t *irq, uint32_t v, void *p) {
  struct pwm *m = p;
  (void)irq;
  if (m->level) m->high += avr->cycle - m->since;
  m->since = avr->cycle;
  m->level = v ? 1 : 0;
  m->edges++;
}
static void on_dir(struct avr_irq_t *irq, uint32_t v, void *p) { (void)irq; ((struct pwm *)p)->dir = v ? 1 : 0; }

static void measure_and_report(void) {
  avr_cycle_count_t span = avr->cycle - window_start;
  if (span < us_to_cycles(PWM_WINDOW_US)) return;
  for (int k = 0; k < 2; k++) {
    struct pwm *m = &motors[k];
    if (m->level) m->high += avr->cycle - m->since;
    m->since = avr->cycle;
    if ((avr->data[m->tccr] & 0x80) && m->edges < 2) m->duty = avr->data[m->ocr];
    else m->duty = (int)(255.0 * m->high / span + 0.5);
    m->high = 0;
    m->edges = 0;
    if (abs(m->duty - m->reported_duty) > 1 || m->dir != m->reported_dir) {
      printf("MOTOR %s duty=%d dir=%d t_us=%.0f\n", m->name, m->duty, m->dir, cycles_to_us(avr->cycle));
      m->reported_duty = m->duty;
      m->reported_dir = m->dir;
    }
  }
  window_start = avr->cycle;
  if (servo_us > 0 && (servo_us - servo_reported > 0.9 || servo_reported - servo_us > 0.9)) {
    printf("SERVO us=%.1f t_us=%.0f\n", servo_us, cycles_to_us(avr->cycle));
    servo_reported = servo_us;
  }
  fflush(stdout);
}

static void hook(char port, int pin, avr_irq_notify_t fn, void *param) {
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), pin), fn, param);
}
static void uart_flags(void) {
  uint32_t flags = 0; /* no poll-sleep (lock-step must not wait on wall time), no stdio echo */
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
}
static void setup_io(void) {
  uart_flags();
  avr_register_vector(avr, &pcint2);
  for (int side = 0; side < 2; side++)
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('E'), 4 + side), 1);
  for (int i = 0; i < 8; i++) hook('A', i, on_trigger, (void *)(intptr_t)i);
  hook('B', 5, on_servo, NULL);                /* D11 OC1A */
  hook('E', 3, on_pwm, &motors[0]);            /* D5 */
  hook('H', 3, on_pwm, &motors[1]);            /* D6 */
  hook('H', 4, on_dir, &motors[0]);            /* D7 */
  hook('H', 5, on_dir, &motors[1]);            /* D8 */
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
}

/* simavr's own messages go to stderr: stdout is the harness's protocol. */
static void log_to_stderr(avr_t *a, const int level, const char *fmt, va_list ap) {
  if (!a || level <= a->log) vfprintf(stderr, fmt, ap);
}

/* ---- running ---- */
static double wall_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e6 + ts.tv_nsec / 1e3;
}
static int run_for(avr_cycle_count_t cycles) {
  avr_cycle_count_t end = avr->cycle + cycles, chunk = us_to_cycles(500);
  while (avr->cycle < end) {
    avr_cycle_count_t stop = avr->cycle + chunk < end ? avr->cycle + chunk : end;
    while (avr->cycle < stop) {
      int state = avr_run(avr);
      if (state == cpu_Done || state == cpu_Crashed) return state;
    }
    pty_read();
    measure_and_report();
  }
  return cpu_Running;
}
static void print_ok(void) {
  printf("OK t_us=%.0f servo_us=%.1f left_duty=%d left_dir=%d right_duty=%d right_dir=%d wdtcsr=%d\n",
         cycles_to_us(avr->cycle), servo_us, motors[0].duty, motors[0].dir, motors[1].duty, motors[1].dir,
         avr->data[0x60]);
  fflush(stdout);
}

static int command(const char *line) {
  unsigned d[8];
  double us;
  if (line[0] == 'R' && sscanf(line + 1, "%u %u %u %u %u %u %u %u", &d[0], &d[1], &d[2], &d[3],
                               &d[4], &d[5], &d[6], &d[7]) == 8) {
    memcpy(dist_mm, d, sizeof d);
  } else if (line[0] == 'E' && sscanf(line + 1, "%u %u", &d[0], &d[1]) == 2) {
    queue_encoder(0, d[0]);
    queue_encoder(1, d[1]);
  } else if (line[0] == 'S' && sscanf(line + 1, "%lf", &us) == 1) {
    pty_read(); /* bytes the PC wrote before this step enter at its start */
    int state = run_for(us_to_cycles(us));
    if (state != cpu_Running) { printf("CRASHED state=%d\n", state); return 0; }
    print_ok();
  } else if (line[0] == 'X') {
    avr_reset(avr);
    uart_flags();
    enc_pending[0] = enc_pending[1] = 0;
    enc_level[0] = enc_level[1] = 1;
    printf("RESET t_us=%.0f\n", cycles_to_us(avr->cycle));
  } else if (line[0] == 'Q') {
    return 0;
  } else if (line[0]) {
    printf("ERR %s\n", line);
  }
  fflush(stdout);
  return 1;
}

/* Lines from fd 0 without stdio buffering, so poll() sees every pending command. */
static int read_commands(int timeout_ms) {
  static char buf[4096];
  static size_t n = 0;
  struct pollfd pfd = {0, POLLIN, 0};
  while (poll(&pfd, 1, timeout_ms) > 0) {
    ssize_t got = read(0, buf + n, sizeof buf - 1 - n);
    if (got <= 0) return 0;
    n += (size_t)got;
    char *nl;
    while ((nl = memchr(buf, '\n', n))) {
      *nl = 0;
      int go = command(buf);
      size_t used = (size_t)(nl - buf) + 1;
      memmove(buf, nl + 1, n - used);
      n -= used;
      if (!go) return 0;
    }
    if (lockstep) return 1;
    timeout_ms = 0;
  }
  return 1;
}

int main(int argc, char **argv) {
  const char *elf = NULL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--lockstep")) lockstep = 1;
    else if (!strcmp(argv[i], "--fast")) fast = 1;
    else elf = argv[i];
  }
  avr_global_logger_set(log_to_stderr);
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (!elf || elf_read_firmware(elf, &fw)) { fprintf(stderr, "usage: %s [--lockstep] [--fast] FIRMWARE.elf\n", argv[0]); return 2; }
  avr = avr_make_mcu_by_name("atmega2560");
  if (!avr) return 2;
  avr_init(avr);
  avr->frequency = 16000000;
  avr->log = 1;
  avr_load_firmware(avr, &fw);
  open_pty();
  setup_io();
  fflush(stdout);
  double t0 = wall_us();
  avr_cycle_count_t c0 = avr->cycle;
  while (read_commands(lockstep ? -1 : 0)) {
    if (lockstep) continue;
    if (run_for(us_to_cycles(1000)) != cpu_Running) { printf("CRASHED\n"); break; }
    double ahead = cycles_to_us(avr->cycle - c0) - (wall_us() - t0);
    if (!fast && ahead > 0) usleep((useconds_t)ahead);
  }
  return 0;
}

