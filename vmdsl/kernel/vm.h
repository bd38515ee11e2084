/*
 * vmdsl kernel: runs a compiled mechanism (a .vmp program, docs/program.md) once per control tick.
 * Plain C99 with libm, no Python: the Python runtime (vmdsl/_kernel.c) and any other host (a C/C++
 * controller, tests/vmp_driver.c) call the same functions.
 *
 * A program is immutable after loading; every mutable value of a controller lives in one context
 * buffer of vm_context_size() doubles (virtual DoFs, mode, timers, counters, parameter values and
 * everything computed from them, node values and Jacobians, outputs). A host may keep any number
 * of contexts per program.
 *
 * Kinematics contract (what the host supplies each tick; docs/program.md, "Kinematics"):
 *   J       6 x nq doubles, column-major: column k is the world-frame spatial velocity of joint
 *           velocity k, rows 0-2 the linear velocity of the point at the world origin [m/s],
 *           rows 3-5 the angular velocity [rad/s] (pinocchio's data.J after
 *           computeJointJacobians, i.e. ReferenceFrame.WORLD);
 *   host_R  per host joint of the program (section 'host'): its world rotation, 3x3 column-major;
 *   host_t  per host joint: its world position [m];
 *   q       the joint positions (nq values [rad, m for prismatic joints], pinocchio's q), read by
 *           the joint coordinates arm.q[i] (op 'joint'); NULL makes them NaN (a non-finite state);
 *   wrench  the measured wrist wrench, 6 values in world axes: the force [N] and torque [N*m] the
 *           tool exerts on the wrist (op 'measured': measured.force, measured.torque); NULL: NaN.
 * With nq = 0 (no robot) kin may be NULL and dq is not read.
 *
 * Conventions (docs/semantics.md): generalised coordinates u = [q; x_virtual] (N = nq + nv); a
 * component on coordinate z with law force F (the force resisting extension) applies -J_z^T F to u;
 * tau is the robot part. Virtual DoFs advance by linearly implicit Euler over the control period h,
 * refused (VM_UNSTABLE) beyond omega h = 2.
 */
#ifndef VM_H
#define VM_H

#include <stddef.h>

#include "vm_table.h"

typedef struct vm_program {
    const vm_layout *L;
    const vm_node *nodes;
    const vm_law *laws;
    const vm_mass *masses;
    const vm_block *blocks;
    const vm_vdof *vdofs;
    const vm_comp *comps;
    const vm_switch *switches;
    const vm_action *actions;
    const vm_mode *modes;
    const vm_toggle *toggles;
    const vm_probe *probes;
    const vm_param *params;
    const vm_pinstr *pinstr;
    const vm_check *checks;
    const vm_slot *slots;
    const vm_initial *initials;
    const vm_near *nears;
    const vm_host *hosts;
    const vm_support *support;
    const vm_select *select;
    const vm_const *consts;
    const char *meta;   /* UTF-8 JSON: names of everything (docs/program.md) */
    size_t meta_len;
    void *data;         /* the program's bytes, owned */
} vm_program;

typedef struct vm_kinematics {
    const double *J;
    const double *const *host_R;
    const double *const *host_t;
    const double *q;
    const double *wrench;
} vm_kinematics;

/* Load a program from the bytes of a .vmp file (copied) or from a file: 0, or -1 with a message
 * in err. Every table is validated: a loaded program never reads outside its context. */
int vm_load(vm_program *prog, const void *bytes, size_t len, char *err, size_t errlen);
int vm_read(vm_program *prog, const char *path, char *err, size_t errlen);
void vm_free(vm_program *prog);

/* Doubles in a context buffer. */
size_t vm_context_size(const vm_program *prog);

/* A fresh context: all zero, the constants, the parameter values the program was compiled with. A
 * host may then change parameter values (block layout.params + layout.pvalue, section 'param'). */
void vm_reset(const vm_program *prog, double *ctx);

/* Start a context at time t0 [s] with the kinematics of the start configuration: initial mode,
 * parameter evaluation, initial() points frozen, masses placed near their points, at rest.
 * VM_OK, or VM_PARAM_ERROR (the status block says which value). */
int vm_init(const vm_program *prog, double *ctx, double t0, const vm_kinematics *kin);

/* Re-evaluate everything computed from parameters (after a host changed parameter values):
 * VM_OK or VM_PARAM_ERROR. */
int vm_refresh(const vm_program *prog, double *ctx);

/* One tick at time t [s] with joint velocities dq [rad/s] (nq values) and the kinematics of the
 * joint positions: switch rules (at most one fires; its actions run here), forces, torques
 * (ctx + layout.tau, nq values [N*m]) and the virtual step. Returns VM_OK, VM_SWITCHED (the event
 * block holds the rule and the energy it injected, the probe block the guard operands before the
 * switch), VM_BAD_INPUT (t, dq or the kinematics not finite: the context is unchanged),
 * VM_UNSTABLE (the virtual step is beyond the control period: the masses were not advanced, the
 * g and d blocks hold the bounds; a switch may have fired before) or VM_PARAM_ERROR (a switch's
 * action made a value that cannot be computed). */
int vm_step(const vm_program *prog, double *ctx, double t, const double *dq, const vm_kinematics *kin);

/* Node values only, at the context's state (after changing it by hand). */
void vm_evaluate(const vm_program *prog, double *ctx, const double *dq, const vm_kinematics *kin);

/* Potential energy stored in the enabled springs at the current node values [J]. */
double vm_stored_energy(const vm_program *prog, const double *ctx);

/* One law on its own (tests): F, dF/dz, dF/dzdot (row-major dim x dim) and the energy; p holds the
 * law's parameters in order, per-axis ones with 3 values. -1 for an unknown law. */
int vm_law_eval(int law, const double *p, const double *z, const double *zd, int dim, double *F, double *dFz,
                double *dFv, double *energy);

#endif
