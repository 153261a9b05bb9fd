/* Firmware of one robot (Arduino Uno, ATmega328P at 16 MHz): wheel commands from the radio link
 * to the motor amplifiers' PWM, with a watchdog stop.
 *
 * The frame (docs/robot-link.md; the host side is devices/robot_link.py):
 *   0xA5, sequence, left level (int16 LE), right level (int16 LE), CRC-8 of bytes 1-5
 * Levels are per mille of full wheel speed, -1000..1000. Each valid frame sets the PWM compare
 * values OCR0A (left, pin 6) and OCR0B (right, pin 5) to 128 + 102 * level / 1000 (10 % to 90 %
 * duty, 50 % standing still: the amplifiers' velocity mode) and is answered with
 *   0x5A, sequence, CRC-8 of the sequence.
 * A bad CRC or garbage is skipped: the parser looks for the next start byte after the one that
 * failed. When no valid frame has arrived for 100 ms both motors stop (50 % duty).
 * With nothing to do the CPU idles (sleep mode IDLE: the timers, the PWM and the UART run on); a
 * received byte or the 1 kHz tick wakes it, so a byte waits at most one loop, not a millisecond.
 *
 * Build: avr-gcc -mmcu=atmega328p -DF_CPU=16000000UL -Os -o robot.elf robot.c
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>

#define START 0xA5
#define ACK 0x5A
#define FRAME 7
#define NEUTRAL 128
#define WATCHDOG_MS 100
#define BAUD 57600UL

static volatile uint8_t rx[64];
static volatile uint8_t rx_head, rx_tail;
static volatile uint32_t ms;

ISR(USART_RX_vect) {
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) & 63);
    if (next != rx_tail) { /* a full buffer drops the byte: the CRC catches it */
        rx[rx_head] = b;
        rx_head = next;
    }
}

ISR(TIMER2_COMPA_vect) { ms++; }

static uint8_t crc8(const uint8_t *p, uint8_t n) {
    uint8_t crc = 0;
    while (n--) {
        crc ^= *p++;
        for (uint8_t i = 0; i < 8; i++)
            crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x07) : (uint8_t)(crc << 1);
    }
    return crc;
}

static uint8_t duty(int16_t level) {
    if (level > 1000) level = 1000;
    if (level < -1000) level = -1000;
    return (uint8_t)(NEUTRAL + (int16_t)((int32_t)level * 102 / 1000));
}

static void put(uint8_t b) {
    while (!(UCSR0A & _BV(UDRE0))) {}
    UDR0 = b;
}

static uint32_t now_ms(void) {
    uint32_t t;
    cli();
    t = ms;
    sei();
    return t;
}

int main(void) {
    /* UART 57600 8N1, double speed (as the Arduino core does at this rate) */
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)(F_CPU / (8UL * BAUD) - 1);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    /* PB0 (pin 8) is high while a complete frame is checked and applied: a scope (or simavr)
     * sees how long the firmware takes per frame */
    DDRB |= _BV(PB0);
    /* Timer0: fast PWM on OC0A (PD6) and OC0B (PD5), 976 Hz; motors standing */
    DDRD |= _BV(PD6) | _BV(PD5);
    OCR0A = NEUTRAL;
    OCR0B = NEUTRAL;
    TCCR0A = _BV(COM0A1) | _BV(COM0B1) | _BV(WGM01) | _BV(WGM00);
    TCCR0B = _BV(CS01) | _BV(CS00);
    /* Timer2: 1 kHz tick for the watchdog */
    TCCR2A = _BV(WGM21);
    TCCR2B = _BV(CS22);  /* clk/64 */
    OCR2A = 249;
    TIMSK2 = _BV(OCIE2A);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();

    uint8_t frame[FRAME];
    uint8_t have = 0;
    uint32_t last_valid = 0;
    uint8_t stopped = 1;
    for (;;) {
        while (rx_tail != rx_head) {
            uint8_t b = rx[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1) & 63);
            if (have == 0 && b != START) continue; /* garbage between frames */
            frame[have++] = b;
            if (have < FRAME) continue;
            PORTB |= _BV(PB0);
            if (crc8(frame + 1, 5) == frame[6]) {
                int16_t left = (int16_t)(frame[2] | (frame[3] << 8));
                int16_t right = (int16_t)(frame[4] | (frame[5] << 8));
                OCR0A = duty(left);
                OCR0B = duty(right);
                last_valid = now_ms();
                stopped = 0;
                PORTB &= (uint8_t)~_BV(PB0);
                put(ACK);
                put(frame[1]);
                put(crc8(frame + 1, 1));
                have = 0;
            } else {
                /* resynchronise: the next start byte after the failed one begins a frame */
                uint8_t k = 1;
                while (k < FRAME && frame[k] != START) k++;
                have = 0;
                while (k < FRAME) frame[have++] = frame[k++];
                PORTB &= (uint8_t)~_BV(PB0);
            }
        }
        if (!stopped && now_ms() - last_valid >= WATCHDOG_MS) {
            OCR0A = NEUTRAL;
            OCR0B = NEUTRAL;
            stopped = 1;
        }
        /* idle until an interrupt; the buffer is checked with interrupts off and the instruction
         * after sei() runs before any pending interrupt, so a byte cannot slip in unseen */
        cli();
        if (rx_tail == rx_head) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
