/*
 * A host of a compiled vmdsl program that is not Python: loads a .vmp with the kernel
 * (vmdsl/kernel/vm.c), reads recorded states and kinematics, runs ticks and prints what they give.
 * Built and run by tests/test_vmp_driver.py, which compares the output with the Python runtime.
 *
 *     vmp_driver PROG.vmp STATES
 *
 * STATES (little-endian): int32 ticks, nq, nhost, 0; then ticks records of doubles
 *     t [s], q[nq] [rad], dq[nq] [rad/s], J[6 nq] (column-major, world frame), per host joint
 *     R[9] (column-major) and p[3] [m]
 * (the kinematics contract of vm.h). The first record starts the context (vm_init at t, q); every
 * further one is a tick (vm_step). Output: one line per record,
 *     init|tick K status S mode M event E jump J tau ... x ... v ... energy ...
 * with every number printed with 17 significant digits.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vm.h"

static void print_values(const char *name, const double *v, int n) {
    printf(" %s", name);
    for (int i = 0; i < n; i++) printf(" %.17g", v[i]);
}

static void print_state(const vm_program *prog, const double *ctx, const char *what, long k, int status) {
    const vm_layout *L = prog->L;
    printf("%s %ld status %d mode %d event %d jump %.17g", what, k, status, (int)ctx[L->mode], (int)ctx[L->event],
           ctx[L->event + 1]);
    print_values("tau", ctx + L->tau, L->nq);
    print_values("x", ctx + L->x, L->nv);
    print_values("v", ctx + L->v, L->nv);
    print_values("energy", ctx + L->energy, VM_E_DISSIPATION_POWER + 1);
    if (status == VM_PARAM_ERROR) print_values("error", ctx + L->status, VM_STATUS_WIDTH);
    printf("\n");
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s PROG.vmp STATES\n", argv[0]);
        return 2;
    }
    vm_program prog;
    char err[256];
    if (vm_read(&prog, argv[1], err, sizeof(err))) {
        fprintf(stderr, "%s: %s\n", argv[1], err);
        return 1;
    }
    FILE *f = fopen(argv[2], "rb");
    int32_t head[4];
    if (!f || fread(head, sizeof(int32_t), 4, f) != 4) {
        fprintf(stderr, "%s: cannot read the states\n", argv[2]);
        return 1;
    }
    const int ticks = head[0], nq = head[1], nhost = head[2];
    const vm_layout *L = prog.L;
    if (nq != L->nq || nhost != L->nhost) {
        fprintf(stderr, "states for %d joints and %d hosts; the program has %d and %d\n", nq, nhost, L->nq, L->nhost);
        return 1;
    }
    const size_t width = 1 + 2 * (size_t)nq + 6 * (size_t)nq + 12 * (size_t)nhost;
    double *rec = malloc(sizeof(double) * width);
    double *ctx = malloc(sizeof(double) * vm_context_size(&prog));
    const double **host_R = malloc(sizeof(double *) * (nhost ? nhost : 1));
    const double **host_t = malloc(sizeof(double *) * (nhost ? nhost : 1));
    if (!rec || !ctx || !host_R || !host_t) return 1;
    const double *dq = rec + 1 + nq, *J = rec + 1 + 2 * nq;
    for (int h = 0; h < nhost; h++) {
        host_R[h] = J + 6 * nq + 12 * h;
        host_t[h] = J + 6 * nq + 12 * h + 9;
    }
    const vm_kinematics kin = {J, host_R, host_t, rec + 1};
    printf("program %d nodes %d laws %d instructions %zu doubles meta %zu bytes\n", L->nnode, L->nlaw, L->npinstr,
           vm_context_size(&prog), prog.meta_len);
    for (long k = 0; k < ticks; k++) {
        if (fread(rec, sizeof(double), width, f) != width) {
            fprintf(stderr, "%s: record %ld is missing\n", argv[2], k);
            return 1;
        }
        if (k == 0) {
            vm_reset(&prog, ctx);
            print_state(&prog, ctx, "init", k, vm_init(&prog, ctx, rec[0], &kin));
        } else {
            print_state(&prog, ctx, "tick", k, vm_step(&prog, ctx, rec[0], dq, &kin));
        }
    }
    fclose(f);
    free(rec);
    free(ctx);
    free(host_R);
    free(host_t);
    vm_free(&prog);
    return 0;
}
