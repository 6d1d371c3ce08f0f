// Copyright 2026 softtwin contributors. Licensed under the Apache License, Version 2.0.
//
// The rig firmware's .elf on a simulated ATmega2560 (simavr), for `twin emulate --firmware`.
// Built at first use into a shared library by twin/rig/board/firmware_sim.py and driven through ctypes
// one physics step at a time (lockstep: the caller runs the board to a cycle, steps the twin,
// paces against the wall clock).
//
// Bridged here: UART0 (the host link) to a pty master fd (bytes read from the fd at the start of
// each run enter the board's receiver at 115200 baud paced by simavr; bytes the board sends are
// written at the end of the run, dropped when nobody reads, as a USB CDC port does); UART1 (the
// sensor link) from a byte queue the caller fills; ADC channels as millivolts; the output
// ports' pin values and a log of their changes with the cycle of each change.
// Not uart_pty from libsimavrparts: its thread feeds host bytes in at whatever board time its
// select() wakes up, outside the lockstep.
#include <errno.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>

#define QCAP 8192   // bytes waiting to enter a UART receiver
#define TXCAP 8192  // bytes the board sent during one run
#define NPORTS 11   // A..L without I
#define CHCAP 1024  // pin changes kept between two drains

typedef struct {
  uint8_t buf[QCAP];
  unsigned head, n;
  int xoff;        // 1 until the receiver is enabled and has room
  int pumping;     // re-entrancy guard: raising an input byte may signal XON again
  avr_irq_t* in;   // UART_IRQ_INPUT
  uint64_t dropped;
} rxq_t;

typedef struct {
  uint64_t cycle;
  uint8_t port, value;
} change_t;

typedef struct fwb fwb_t;
typedef struct {
  fwb_t* b;
  int port;
} pinctx_t;

struct fwb {
  avr_t* avr;
  int fd;
  pinctx_t pc[NPORTS];
  rxq_t rx[2];  // 0: UART0 (host), 1: UART1 (sensor)
  uint8_t tx[TXCAP];
  unsigned ntx;
  uint8_t pins[NPORTS];
  change_t ch[CHCAP];
  unsigned nch;
  uint64_t st[16];  // see fwb_stats
  uint64_t loop_last, tick_rise, tick_last_rise;  // marker cycles (port L, below)
  int state;
};

enum { ST_HOST_RX, ST_HOST_TX, ST_TX_DROPPED, ST_SENSOR_RX, ST_PIN_CHANGES, ST_CHANGES_LOST,
       ST_RX0_LOST, ST_RX1_LOST, ST_LOOP_PASSES, ST_LOOP_MAX, ST_TICKS, ST_TICK_MAX,
       ST_TICK_GAP_MAX, ST_FRAMES_DROPPED };
#define PORT_L 10  // kPorts index of 'L': the sketch's timing markers, not logged as changes

static const char kPorts[NPORTS] = {'A', 'B', 'C', 'D', 'E', 'F', 'G', 'H', 'J', 'K', 'L'};

static void pump(rxq_t* q) {
  if (q->pumping) return;
  q->pumping = 1;
  while (!q->xoff && q->n > 0) {
    uint8_t c = q->buf[q->head];
    q->head = (q->head + 1) % QCAP;
    q->n--;
    avr_raise_irq(q->in, c);
  }
  q->pumping = 0;
}

static void push(rxq_t* q, const uint8_t* b, unsigned n) {
  for (unsigned i = 0; i < n; i++) {
    if (q->n == QCAP) {
      q->dropped++;
      continue;
    }
    q->buf[(q->head + q->n) % QCAP] = b[i];
    q->n++;
  }
}

static void on_xon(avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  rxq_t* q = (rxq_t*)param;
  if (value) {
    q->xoff = 0;
    pump(q);
  }
}

static void on_xoff(avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  ((rxq_t*)param)->xoff = value ? 1 : 0;
}

static void on_tx(avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  fwb_t* b = (fwb_t*)param;
  if (b->ntx < TXCAP) {
    b->tx[b->ntx++] = (uint8_t)value;
  } else {
    b->st[ST_TX_DROPPED]++;
  }
}

static void on_sensor_tx(avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;  // the firmware never writes to the sensor; nothing is bridged back
}

// The sketch's markers on port L, timed to the cycle: PL0 toggles at each loop() pass (the
// longest interval between two passes is the loop's worst time, interrupts included), PL1 is
// high while a regulator tick runs (its longest duration; the longest interval between two
// tick starts is the tick's worst period), PL2 toggles at each TX frame the ring dropped.
static void on_markers(fwb_t* b, uint8_t old, uint8_t v) {
  const uint64_t now = b->avr->cycle;
  const uint8_t flip = old ^ v;
  if (flip & 1) {
    if (b->st[ST_LOOP_PASSES] > 0 && now - b->loop_last > b->st[ST_LOOP_MAX]) {
      b->st[ST_LOOP_MAX] = now - b->loop_last;
    }
    b->loop_last = now;
    b->st[ST_LOOP_PASSES]++;
  }
  if ((flip & 2) && (v & 2)) {
    if (b->st[ST_TICKS] > 0 && now - b->tick_last_rise > b->st[ST_TICK_GAP_MAX]) {
      b->st[ST_TICK_GAP_MAX] = now - b->tick_last_rise;
    }
    b->tick_rise = b->tick_last_rise = now;
    b->st[ST_TICKS]++;
  } else if ((flip & 2) && b->st[ST_TICKS] > 0 && now - b->tick_rise > b->st[ST_TICK_MAX]) {
    b->st[ST_TICK_MAX] = now - b->tick_rise;
  }
  if (flip & 4) b->st[ST_FRAMES_DROPPED]++;
}

static void on_pins(avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  pinctx_t* c = (pinctx_t*)param;
  fwb_t* b = c->b;
  uint8_t v = (uint8_t)value;
  if (b->pins[c->port] == v) return;
  if (c->port == PORT_L) {
    on_markers(b, b->pins[PORT_L], v);
    b->pins[PORT_L] = v;
    return;
  }
  b->pins[c->port] = v;
  b->st[ST_PIN_CHANGES]++;
  if (b->nch < CHCAP) {
    b->ch[b->nch].cycle = b->avr->cycle;
    b->ch[b->nch].port = (uint8_t)kPorts[c->port];
    b->ch[b->nch].value = v;
    b->nch++;
  } else {
    b->st[ST_CHANGES_LOST]++;
  }
}

static void quiet_logger(avr_t* avr, const int level, const char* format, va_list ap) {
  if (level <= LOG_WARNING && (!avr || avr->log >= level)) vfprintf(stderr, format, ap);
}

static void no_sleep(avr_t* avr, avr_cycle_count_t how_long) {
  (void)avr;
  (void)how_long;  // simulated time jumps; pacing is the caller's
}

static void quiet_uart(avr_t* avr, char name) {
  uint32_t f = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS(name), &f);
  f &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);  // no console, no usleep
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS(name), &f);
}

static void hook_uart(fwb_t* b, int i, char name, avr_irq_notify_t tx) {
  rxq_t* q = &b->rx[i];
  q->xoff = 1;
  q->in = avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ(name), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ(name), UART_IRQ_OUT_XON),
                          on_xon, q);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ(name), UART_IRQ_OUT_XOFF),
                          on_xoff, q);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ(name), UART_IRQ_OUTPUT), tx,
                          b);
  quiet_uart(b->avr, name);
}

// The .elf on an ATmega2560 at `freq` Hz, UART0 on `fd` (a non-blocking pty master); NULL when
// the file cannot be read. The caller owns fd.
fwb_t* fwb_open(const char* elf, uint32_t freq, int fd) {
  avr_global_logger_set(quiet_logger);  // stdout carries the port path: simavr talks on stderr
  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(elf, &fw) != 0 || fw.flashsize == 0) return NULL;
  strcpy(fw.mmcu, "atmega2560");
  fw.frequency = freq;
  avr_t* avr = avr_make_mcu_by_name(fw.mmcu);
  if (!avr) return NULL;
  fwb_t* b = calloc(1, sizeof(fwb_t));
  if (!b) return NULL;
  b->avr = avr;
  b->fd = fd;
  avr_init(avr);
  avr->log = LOG_ERROR;
  avr->sleep = no_sleep;
  avr_load_firmware(avr, &fw);
  avr->frequency = freq;
  avr->vcc = avr->avcc = avr->aref = 5000;  // mV: the Mega's 5 V rail is the ADC reference
  hook_uart(b, 0, '0', on_tx);
  hook_uart(b, 1, '1', on_sensor_tx);
  for (int p = 0; p < NPORTS; p++) {
    b->pc[p].b = b;
    b->pc[p].port = p;
    avr_irq_t* irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(kPorts[p]), IOPORT_IRQ_PIN_ALL);
    if (irq) avr_irq_register_notify(irq, on_pins, &b->pc[p]);
  }
  b->state = cpu_Running;
  return b;
}

static void host_read(fwb_t* b) {
  uint8_t buf[4096];
  for (;;) {
    ssize_t n = read(b->fd, buf, sizeof(buf));
    if (n <= 0) return;  // EAGAIN: nothing yet; EIO: no host has the port open
    push(&b->rx[0], buf, (unsigned)n);
    b->st[ST_HOST_RX] += (uint64_t)n;
  }
}

static void host_write(fwb_t* b) {
  unsigned off = 0;
  while (off < b->ntx) {
    ssize_t n = write(b->fd, b->tx + off, b->ntx - off);
    if (n < 0) {
      if (errno == EINTR) continue;
      b->st[ST_TX_DROPPED] += b->ntx - off;  // nobody reads: a USB CDC port drops too
      break;
    }
    off += (unsigned)n;
    b->st[ST_HOST_TX] += (uint64_t)n;
  }
  b->ntx = 0;
}

// Run the board up to `until` cycles (host bytes read first, board output written after).
// Returns 0, or the simavr state (cpu_Done, cpu_Crashed) when the firmware stopped.
int fwb_run(fwb_t* b, uint64_t until) {
  if (b->state == cpu_Done || b->state == cpu_Crashed) return b->state;
  host_read(b);
  pump(&b->rx[0]);
  pump(&b->rx[1]);
  while (b->avr->cycle < until) {
    int s = avr_run(b->avr);
    if (s == cpu_Done || s == cpu_Crashed) {
      b->state = s;
      break;
    }
  }
  host_write(b);
  return b->state == cpu_Done || b->state == cpu_Crashed ? b->state : 0;
}

// Bytes that reach the sensor UART's receiver from now on (paced at its baud rate by simavr).
void fwb_sensor(fwb_t* b, const uint8_t* data, unsigned n) {
  push(&b->rx[1], data, n);
  b->st[ST_SENSOR_RX] += n;
  pump(&b->rx[1]);
}

// The voltage on analog input `channel` (0..15) [mV].
void fwb_adc(fwb_t* b, int channel, uint32_t millivolts) {
  avr_raise_irq(avr_io_getirq(b->avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel), millivolts);
}

uint64_t fwb_cycle(const fwb_t* b) { return b->avr->cycle; }

// Pin values of port 'A'..'L' (outputs as driven, inputs as read); 0 for an unknown port.
uint8_t fwb_pins(const fwb_t* b, char port) {
  for (int p = 0; p < NPORTS; p++) {
    if (kPorts[p] == port) return b->pins[p];
  }
  return 0;
}

// Copy up to `max` pin changes since the last call: cycles[i], ports[i] ('A'..), values[i].
unsigned fwb_changes(fwb_t* b, uint64_t* cycles, uint8_t* ports, uint8_t* values, unsigned max) {
  unsigned n = b->nch < max ? b->nch : max;
  for (unsigned i = 0; i < n; i++) {
    cycles[i] = b->ch[i].cycle;
    ports[i] = b->ch[i].port;
    values[i] = b->ch[i].value;
  }
  memmove(b->ch, b->ch + n, (b->nch - n) * sizeof(change_t));
  b->nch -= n;
  return n;
}

// out[0..13]: host bytes in, host bytes out, host bytes dropped (no reader), sensor bytes in,
// pin changes, pin changes not logged, host / sensor bytes lost to a full input queue; the
// markers (on_markers): loop passes, the longest loop pass [cycles], regulator ticks, the
// longest tick [cycles], the longest interval between two ticks [cycles], TX frames dropped.
void fwb_stats(const fwb_t* b, uint64_t* out) {
  memcpy(out, b->st, 14 * sizeof(uint64_t));
  out[ST_RX0_LOST] = b->rx[0].dropped;
  out[ST_RX1_LOST] = b->rx[1].dropped;
}

void fwb_close(fwb_t* b) {
  if (!b) return;
  avr_terminate(b->avr);  // frees the flash and RAM; the mcu struct is left (one per process)
  free(b);
}
