/* The robot firmware under simavr, its UART bridged to a pseudo-terminal (tests only).
 *
 * Usage: harness [-r] robot.elf
 * -r: real time (simulated time kept at or behind the wall clock, sleeping when ahead), so the
 * firmware's 100 ms watchdog is wall-clock time and the process takes only the CPU it needs;
 * without it simavr runs as fast as it can. The firmware idles between bytes: simavr then jumps
 * to the next timer event, and this harness alone decides how long that takes in wall time
 * (simavr's own sleep callback, which would sleep the idle time again, is replaced).
 * Prints "pty <path>" once the UART is on a pseudo-terminal, then "pwm <OCR0A> <OCR0B> <cycle>"
 * every time either PWM compare register changes, and "pin <0|1> <cycle>" when PB0 changes (high
 * while the firmware checks and applies a frame), with the simulated cycle count (16 MHz).
 * Build: gcc -O2 -o harness harness.c -lsimavr -lsimavrparts -lelf -lpthread -lutil
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <simavr/parts/uart_pty.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>

#define OCR0A_ADDR 0x47 /* data-space addresses of the ATmega328P's OCR0A and OCR0B */
#define OCR0B_ADDR 0x48
#define PORTB_ADDR 0x25 /* PB0 is high while the firmware handles a frame */

static uart_pty_t uart;

/* simavr calls this with the cycles the sleeping CPU skipped: the main loop keeps the time */
static void skip_sleep(avr_t *avr, avr_cycle_count_t how_long) {
    (void)avr;
    (void)how_long;
}

static double wall_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
    int realtime = argc == 3 && strcmp(argv[1], "-r") == 0;
    if (argc != 2 && !realtime) {
        fprintf(stderr, "usage: %s [-r] robot.elf\n", argv[0]);
        return 2;
    }
    const char *elf = argv[argc - 1];
    elf_firmware_t fw = {0};
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "cannot read %s\n", elf);
        return 1;
    }
    avr_t *avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "no atmega328p in this simavr\n");
        return 1;
    }
    avr_init(avr);
    avr->frequency = 16000000;
    avr->sleep = skip_sleep;
    avr_load_firmware(avr, &fw);
    uart_pty_init(avr, &uart);
    uart_pty_connect(&uart, '0');
    printf("pty %s\n", uart.pty.slavename);
    fflush(stdout);
    /* SIGTERM ends the process at once (the default): the UART's thread is not joined */
    uint8_t a = avr->data[OCR0A_ADDR], b = avr->data[OCR0B_ADDR];
    uint8_t pin = avr->data[PORTB_ADDR] & 1;
    double start = wall_s();
    avr_cycle_count_t next_check = 16000; /* 1 ms of simulated time */
    for (;;) {
        if (realtime && avr->cycle >= next_check) {
            next_check = avr->cycle + 16000;
            double ahead = (double)avr->cycle / avr->frequency - (wall_s() - start);
            if (ahead > 0.0005) {
                struct timespec ts = {0, (long)(ahead * 1e9)};
                nanosleep(&ts, NULL);
            }
        }
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "firmware stopped (state %d)\n", state);
            break;
        }
        uint8_t np = avr->data[PORTB_ADDR] & 1;
        if (np != pin) {
            pin = np;
            printf("pin %u %llu\n", pin, (unsigned long long)avr->cycle);
            fflush(stdout);
        }
        uint8_t na = avr->data[OCR0A_ADDR], nb = avr->data[OCR0B_ADDR];
        if (na != a || nb != b) {
            a = na;
            b = nb;
            printf("pwm %u %u %llu\n", a, b, (unsigned long long)avr->cycle);
            fflush(stdout);
        }
    }
    return 1;
}
