/*
 * tonus behaviour plugin ABI, version 1.
 *
 * A plugin is a shared library that exports one symbol:
 *
 *     const tonus_plugin_vtable *tonus_plugin_entry(void);
 *
 * returning a table that lives as long as the library. Units are SI: rad,
 * rad/s, rad/s^2, N·m on a revolute joint; m, m/s, m/s^2, N on a prismatic one.
 * Output torques are the torque the behaviour renders ON THE PERSON's limb at
 * each joint (a resisting tissue pushes against the motion).
 *
 * step() runs in a 1 kHz loop: no allocation, no locks, no I/O. It returns 0,
 * or non-zero to report a fault (the host then drops the behaviour).
 */
#ifndef TONUS_PLUGIN_H
#define TONUS_PLUGIN_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define TONUS_PLUGIN_ABI_VERSION 1u
#define TONUS_MAX_JOINTS 8
/* activity: a behaviour that only takes energy from the person (a
 * resistance), or one that may give it (an assistance). */
#define TONUS_PASSIVE 0u
#define TONUS_ACTIVE 1u

typedef struct tonus_joint_input {
    double position;      /* rad (m) */
    double velocity;      /* rad/s (m/s) */
    double acceleration;  /* rad/s^2 (m/s^2) */
    double user_torque;   /* N·m (N): estimated torque the person applies */
} tonus_joint_input;

typedef struct tonus_input {
    double time_s;        /* since the behaviour was created */
    double dt_s;          /* step period */
    uint32_t joints;      /* joints in use, <= TONUS_MAX_JOINTS */
    uint32_t reserved;
    tonus_joint_input joint[TONUS_MAX_JOINTS];
} tonus_input;

typedef struct tonus_output {
    double torque[TONUS_MAX_JOINTS];     /* N·m (N) on the person */
    double stiffness[TONUS_MAX_JOINTS];  /* N·m/rad (N/m), optional */
    double damping[TONUS_MAX_JOINTS];    /* N·m·s/rad (N·s/m), optional */
    uint32_t impedance_mask;             /* bit i: joint i's impedance is valid */
    uint32_t reserved;
} tonus_output;

/* A numeric parameter. The unit is also the suffix of the name
 * (tau_avg_nm, catch_angle_deg), so a session value in another unit is caught. */
typedef struct tonus_param {
    const char *name;
    const char *unit;
    double min;
    double max;
    double default_value;
    const char *help;     /* one line */
} tonus_param;

/* A named value of one parameter, set by a choice option. */
typedef struct tonus_setting {
    const char *param;
    double value;
} tonus_setting;

typedef struct tonus_option {
    const char *name;     /* e.g. "1+" */
    const tonus_setting *settings;
    size_t count;
} tonus_option;

/* A clinical choice (a preset selector) such as mas = "1+" or muscle = "biceps". */
typedef struct tonus_choice {
    const char *key;
    const char *help;
    const tonus_option *options;
    size_t count;
    size_t default_option;
} tonus_choice;

typedef struct tonus_plugin_vtable {
    uint32_t abi_version;  /* TONUS_PLUGIN_ABI_VERSION */
    uint32_t size;         /* sizeof(tonus_plugin_vtable) */
    const char *name;      /* what a session writes: behaviour.name */
    const char *version;
    const char *description;
    const tonus_param *params;
    size_t param_count;
    const tonus_choice *choices;
    size_t choice_count;
    /* values: one per parameter, in order, already checked against min/max.
     * On failure return NULL and write a message into error (error_len bytes). */
    void *(*create)(const double *values, size_t count, char *error, size_t error_len);
    int32_t (*step)(void *instance, const tonus_input *input, tonus_output *output);
    void (*reset)(void *instance);
    void (*destroy)(void *instance);
    /* Appended to version 1: a table whose size ends before it (a plugin
     * built against the earlier header) is passive. */
    uint32_t activity;     /* TONUS_PASSIVE or TONUS_ACTIVE */
    uint32_t reserved;     /* 0 */
} tonus_plugin_vtable;

const tonus_plugin_vtable *tonus_plugin_entry(void);

#ifdef __cplusplus
}
#endif

#endif /* TONUS_PLUGIN_H */
