/* Sensor calibrations shared by the arms' wiring tables (docs/firmware.md). */
#ifndef PAMRIG_WIRING_H
#define PAMRIG_WIRING_H

#include "pamrig.h"

/** ADC resolution: 10 bits on AVR (Mega 2560), 12 bits on the Due and the host build. */
#ifndef PAMRIG_ADC_BITS
#if defined(__AVR__)
#define PAMRIG_ADC_BITS 10
#else
#define PAMRIG_ADC_BITS 12
#endif
#endif
#define PAMRIG_ADC_FULL_SCALE ((1L << PAMRIG_ADC_BITS) - 1L)

/** Pressure transducer 0..1 MPa gauge with a ratiometric 10..90 % output: gauge
 *  pressure [Pa] = (raw / full scale - 0.1) / 0.8 * 1e6. Readings below 5 % or above
 *  95 % of full scale mean an open or shorted wire. */
#define PAMRIG_PRESSURE_SENSOR(name)                                                             \
    {name, PAMRIG_SENSOR_LINEAR, 1.0e6f / (0.8f * (float)PAMRIG_ADC_FULL_SCALE), -1.25e5f,        \
     (int32_t)(PAMRIG_ADC_FULL_SCALE / 20L), (int32_t)(PAMRIG_ADC_FULL_SCALE - PAMRIG_ADC_FULL_SCALE / 20L), 0}

/** Incremental encoder, 3600 lines with x4 decoding: 14400 counts per turn (0.025 deg),
 *  zeroed at power-up with the joint at `home` [rad]. */
#define PAMRIG_ENCODER_COUNTS_PER_TURN 14400L
#define PAMRIG_ENCODER(name, home)                                                               \
    {name, PAMRIG_SENSOR_LINEAR, 6.2831853071795864769f / (float)PAMRIG_ENCODER_COUNTS_PER_TURN, \
     (float)(home), -PAMRIG_ENCODER_COUNTS_PER_TURN, PAMRIG_ENCODER_COUNTS_PER_TURN, 0}

/** The rate of output `source`, by finite difference over the tick. */
#define PAMRIG_RATE(name, source) {name, PAMRIG_SENSOR_RATE, 0.0f, 0.0f, 0, 0, source}

#endif
