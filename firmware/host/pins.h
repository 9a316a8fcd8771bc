/*
 * The pin channel of the host build: what the board's pins carry, as messages on a
 * SOCK_SEQPACKET socket between the firmware and the plant process
 * (orchestrator/hil/firmware_plant.py mirrors these layouts with `struct`).
 * Little-endian, packed, native to the one machine both ends run on.
 *
 *   firmware -> plant  pin_hello once: the arm's schema hash, tick, PWM period and the
 *                      calibration of every sensor pin (counts -> SI);
 *   plant -> firmware  pin_sample for tick 0 (the plant at reset);
 *   then per tick k    firmware -> plant pin_outputs(k): the output pins from tick k on;
 *                      plant -> firmware pin_sample(k + 1): the plant advanced by one
 *                      tick under them, read by the firmware at tick k + 1.
 */
#ifndef PAMRIG_PINS_H
#define PAMRIG_PINS_H

#include <stdint.h>

#include "pamrig.h"

#define PIN_PROTOCOL_VERSION 1u
#define PIN_HELLO_TAG 0x48u   /* 'H' */
#define PIN_OUTPUTS_TAG 0x4Fu /* 'O' */
#define PIN_SAMPLE_TAG 0x53u  /* 'S' */

#pragma pack(push, 1)
typedef struct {
    uint8_t kind; /* pamrig_sensor_kind */
    float scale, offset;
    int32_t raw_min, raw_max;
} pin_sensor;

typedef struct {
    uint8_t tag;
    uint16_t version;
    uint32_t tick_us;
    uint32_t pwm_period_us;
    uint32_t schema_hash;
    uint8_t n_inputs, n_outputs;
    uint8_t actuator_kind[PAMRIG_N_INPUTS]; /* pamrig_actuator_kind */
    pin_sensor sensors[PAMRIG_N_OUTPUTS];
} pin_hello;

typedef struct {
    uint8_t tag;
    uint32_t tick;
    uint8_t run_lamp; /* 1 while the rig applies commanded inputs (state RUNNING) */
    float levels[PAMRIG_N_INPUTS]; /* volts, or the PWM duty latched at the period start */
} pin_outputs;

typedef struct {
    uint8_t tag;
    uint32_t tick;
    int32_t raw[PAMRIG_N_OUTPUTS]; /* ADC or encoder counts; 0 for rate outputs */
} pin_sample;
#pragma pack(pop)

#endif
