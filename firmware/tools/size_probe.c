/* What a board keeps of the core: one rig, fed bytes and ticks. Linked alone (no
 * vector table, no HAL) only to measure the flash and RAM the core takes. */
#include "pamrig.h"

static pamrig rig;
static volatile uint8_t line[64];
static volatile int32_t pins[PAMRIG_N_OUTPUTS];
static volatile float actuators[PAMRIG_N_INPUTS];

static void send(void *context, const uint8_t *bytes, size_t length)
{
    (void)context;
    for (size_t i = 0; i < length && i < sizeof line; i++)
        line[i] = bytes[i];
}

void size_probe_main(void);
void size_probe_main(void)
{
    int32_t raw[PAMRIG_N_OUTPUTS];
    float levels[PAMRIG_N_INPUTS];
    uint8_t received[sizeof line];
    for (unsigned k = 0; k < PAMRIG_N_OUTPUTS; k++)
        raw[k] = pins[k];
    pamrig_init(&rig, &pamrig_arm_wiring, 4, 1000, send, 0, 0, raw);
    for (uint32_t t = 1;; t++) {
        for (unsigned i = 0; i < sizeof line; i++)
            received[i] = line[i];
        pamrig_receive(&rig, received, sizeof received);
        for (unsigned k = 0; k < PAMRIG_N_OUTPUTS; k++)
            raw[k] = pins[k];
        pamrig_tick(&rig, t * 1000u, raw, levels);
        for (unsigned k = 0; k < PAMRIG_N_INPUTS; k++)
            actuators[k] = levels[k] + (float)pamrig_pwm_level(&rig.pwm, k, t * 1000u);
    }
}
