/* PamSpringGearArm (seed 001): four on/off valves, two encoders, two pressure transducers. */
#include "wiring.h"

static const pamrig_actuator actuators[] = {
    {"pam1_inlet_duty", PAMRIG_ACTUATOR_PWM_DUTY, 0.0f, 1.0f},
    {"pam1_exhaust_duty", PAMRIG_ACTUATOR_PWM_DUTY, 0.0f, 1.0f},
    {"pam2_inlet_duty", PAMRIG_ACTUATOR_PWM_DUTY, 0.0f, 1.0f},
    {"pam2_exhaust_duty", PAMRIG_ACTUATOR_PWM_DUTY, 0.0f, 1.0f},
};

/* home: the arm at rest with both muscles exhausted, 131 deg and -38 deg */
static const pamrig_sensor sensors[] = {
    PAMRIG_ENCODER("joint1_angle", 2.2863813201125716),
    PAMRIG_ENCODER("joint2_angle", -0.6632251157578452),
    PAMRIG_RATE("joint1_velocity", 0),
    PAMRIG_RATE("joint2_velocity", 1),
    PAMRIG_PRESSURE_SENSOR("pam1_pressure"),
    PAMRIG_PRESSURE_SENSOR("pam2_pressure"),
};

typedef char actuators_match_schema[sizeof actuators / sizeof actuators[0] == PAMRIG_N_INPUTS ? 1 : -1];
typedef char sensors_match_schema[sizeof sensors / sizeof sensors[0] == PAMRIG_N_OUTPUTS ? 1 : -1];

/* 20 ms valve PWM, the period the plant FMU models (pwm_period) */
const pamrig_wiring pamrig_arm_wiring = {actuators, sensors, 20000ul};
