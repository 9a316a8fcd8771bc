/* PamAntagonisticArm (seed 000): two 5/3 proportional valves (0..10 V, closed centre at
 * 5 V), two encoders, four pressure transducers. */
#include "wiring.h"

static const pamrig_actuator actuators[] = {
    {"valve1_voltage", PAMRIG_ACTUATOR_VOLTAGE, 0.0f, 10.0f},
    {"valve2_voltage", PAMRIG_ACTUATOR_VOLTAGE, 0.0f, 10.0f},
};

/* home: both joints at 0 rad */
static const pamrig_sensor sensors[] = {
    PAMRIG_ENCODER("joint1_angle", 0.0),
    PAMRIG_ENCODER("joint2_angle", 0.0),
    PAMRIG_RATE("joint1_velocity", 0),
    PAMRIG_RATE("joint2_velocity", 1),
    PAMRIG_PRESSURE_SENSOR("pam1a_pressure"),
    PAMRIG_PRESSURE_SENSOR("pam1b_pressure"),
    PAMRIG_PRESSURE_SENSOR("pam2a_pressure"),
    PAMRIG_PRESSURE_SENSOR("pam2b_pressure"),
};

typedef char actuators_match_schema[sizeof actuators / sizeof actuators[0] == PAMRIG_N_INPUTS ? 1 : -1];
typedef char sensors_match_schema[sizeof sensors / sizeof sensors[0] == PAMRIG_N_OUTPUTS ? 1 : -1];

const pamrig_wiring pamrig_arm_wiring = {actuators, sensors, 20000ul};
