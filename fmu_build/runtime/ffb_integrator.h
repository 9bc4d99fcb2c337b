/*
 * ffb_integrator.h - linearly implicit (Rosenbrock / W) integrator for the five-bar plant
 *   M(z) z'' = f(z, z', tau),   state x = [z'; z] (NX = 2 NZ), tau held constant over a call.
 *
 * Method (transformed Rosenbrock form, Hairer & Wanner, Solving ODEs II, sec. IV.7):
 *   Y_i = x + sum_{j<i} a_ij U_j
 *   (I/(h g) - A) U_i = F(Y_i) + sum_{j<i} (c_ij/h) U_j,     x_new = x + sum_i m_i U_i,
 * with F(x) = [M^-1 f; z'] and A an approximation of dF/dx built from a *frozen* residual Jacobian
 * J = d(M a - f)/dx = [C | K] (damping-like and stiffness-like blocks) and the mass matrix M0,
 * all taken at one point:  A = [[-M0^-1 C, -M0^-1 K], [I, 0]].
 * The 2NZ x 2NZ stage system is reduced exactly to NZ x NZ with the second-order structure:
 *   (M0 + hg C + (hg)^2 K) U_v = hg (M0 R_v - hg K R_z),   U_z = hg (R_z + U_v),
 * so one LU of an NZ x NZ matrix serves every stage and substep while h and J stay unchanged.
 * F itself is always evaluated exactly (mass matrix + Cholesky per stage).
 *
 * Settings: method; fixed substeps (error_control = 0: each communication step H is split
 * into ceil(H/hmax) equal substeps) or error control (error_control = 1, RODAS methods: the
 * last stage increment is the embedded error estimate; substeps between hmin and hmax); how
 * often the Jacobian is refreshed; a graded start after input jumps; optionally the DAE stage form
 * (residual f - M a per stage instead of M^-1 f, see ffb_integrator.c).
 * No global mutable state: everything lives in the structs below, owned by the caller.
 */
#ifndef FFB_INTEGRATOR_H
#define FFB_INTEGRATOR_H

#include <stddef.h>

#include "ffb_enums.h"
#include "ffb_model_glue.h"

#define FFB_MAX_STAGES 8

/* The methods FFB_METHOD_* (ids of the Integer parameter integrator_method) and their names come
 * from the interface table (generated ffb_enums.h); the tableaux below are this file's. */

enum {
    FFB_INTEG_OK = 0,
    FFB_INTEG_MASS_NOT_SPD = 1, /* mass matrix not positive definite at a stage */
    FFB_INTEG_NONFINITE = 2,    /* non-finite state, force or Jacobian */
    FFB_INTEG_SINGULAR = 3,     /* Newton (W) matrix singular */
    FFB_INTEG_MODEL = 4,        /* a generated model function reported failure */
    FFB_INTEG_BAD_SETTINGS = 5,
    FFB_INTEG_OUT_OF_RANGE = 6, /* elastic displacement beyond the model's validity */
    FFB_INTEG_WORK_LIMIT = 7,   /* FFB_MAX_SUBSTEPS substeps tried without reaching H */
    FFB_INTEG_WORKING_MODE = 8  /* the cranks left the elbow-out working mode (or B = D) */
};

/* Maximum work of one ffb_integ_advance call (one fmi2DoStep): substeps tried, accepted or
 * rejected, not counting the at most FFB_MAX_RESTART_LEVELS + 1 substeps of a graded start.
 * A step that needs more with fixed substeps (H / hmax above it) is refused before any work;
 * error control that reaches it stops at the last accepted substep (FFB_INTEG_WORK_LIMIT).
 * At 35-115 us per substep (default mesh, RODAS5P-DAE, depending on the machine's load) that is
 * 0.7-2.3 s of computation; with the default integrator_hmax of 1 ms it allows H up to 20 s. */
#define FFB_MAX_SUBSTEPS 20000L
#define FFB_MAX_RESTART_LEVELS 20

/* Smallest communication step [s] the integrator takes: below it 1/h and the stage
 * coefficients c_ij / h lose their meaning (and a subnormal h overflows 1/h). */
#define FFB_MIN_STEP 1e-15

/* Error control: velocities are weighted against positions with this frequency [rad/s]
 * (about the 170-190 Hz modes that dominate the error). */
#define FFB_ERR_OMEGA 1000.0

/* Norms of the embedded error estimate: FFB_ERRNORM_* and FFB_N_ERRNORMS (ids of the Integer
 * parameter integrator_error_norm) come from the interface table (generated ffb_enums.h);
 * see ffb_err_norm in ffb_integrator.c. */

/* Elastic DOFs (global-frame displacements [m] and rotations [rad]) beyond this magnitude mean
 * the small-deformation finite-element model no longer applies (links are 0.3..0.6 m long):
 * the integration is treated as divergent rather than returning absurd finite values. */
#define FFB_U_LIMIT 1.0

/* Method coefficients in transformed form (built from the constant tables by ffb_tableau_init). */
typedef struct {
    int method;
    int stages;
    int order;
    double gamma;
    double a[FFB_MAX_STAGES][FFB_MAX_STAGES];
    double c[FFB_MAX_STAGES][FFB_MAX_STAGES];
    double m[FFB_MAX_STAGES];
    int reuse_prev[FFB_MAX_STAGES]; /* stage argument equals the previous one: reuse F */
    int dae;                        /* stages solved in the DAE form */
    const char *name;
} ffb_tableau;

/* Settings and memory of the integrator that belong to the simulation state (plain data:
 * copied by fmi2GetFMUstate and serialized byte for byte). All zero is the state at rest with
 * no Jacobian and zero statistics. The members are ordered so that the struct has no padding
 * (ints in pairs, then doubles, then the pivots; ffb_fmu_model.c checks the size): every byte
 * of a serialized state belongs to a member that fmi2DeSerializeFMUstate validates. */
typedef struct {
    int method;
    int jac_interval;   /* 0: refresh J every substep; k >= 1: every k communication steps */
    int restart_levels; /* graded substeps after an input jump: 0 = off, L = down to h/2^L */
    int jac_valid;
    int jac_age;        /* communication steps since the last refresh */
    int w_valid;
    int error_control;  /* 1: error-controlled substeps with tol (RODAS methods), 0: fixed */
    int error_norm;     /* error control's norm of the estimate: FFB_ERRNORM_* */
    double hmax;         /* maximal internal step [s] */
    double restart_dtau; /* input jump [N.m] above which the graded start is used */
    double tau_prev[2];  /* input of the previous communication step */
    double tol;          /* error control: local error tolerance */
    double h_next;       /* error control: proposed next substep (0 = none yet) */
    double h_jump;       /* error control: first substep after a small input change (one
                          * below restart_dtau), as the last such step proposed (0 = none) */
    double hmin;         /* error control: smallest substep; a step at hmin is accepted */
    double w_h;          /* step size the W factorization belongs to */
    double M0[FFB_N_Z * FFB_N_Z];
    double C0[FFB_N_Z * FFB_N_Z];
    double K0[FFB_N_Z * FFB_N_Z];
    double W[FFB_N_Z * FFB_N_Z];
    /* statistics */
    double n_steps, n_feval, n_jac, n_lu, n_restarts, n_rejected;
    /* row interchanges of the LU of W (LAPACK convention: row k was swapped with piv[k] >= k);
     * one more slot when N_Z is odd keeps the size a multiple of 8 (it stays 0) */
    int piv[FFB_N_Z + FFB_N_Z % 2];
} ffb_integ_state;

/* Scratch memory (not part of the state). */
typedef struct {
    ffb_tableau tab;
    int tab_method; /* method the tableau was built for, -1 if none */
    double U[FFB_MAX_STAGES][FFB_N_X];
    double Y[FFB_N_X];
    double F[FFB_N_X];
    double R[FFB_N_X];
    double rhs[FFB_N_Z];
    double Ms[FFB_N_Z * FFB_N_Z];
    double J[FFB_N_Z * FFB_N_X];
    double acc[FFB_N_Z];
    double xnew[FFB_N_X];
    double F0[FFB_N_X]; /* F at the point of the last Jacobian refresh */
    /* DAE form: stage increments of (z, v, a) and work vectors */
    double Ud[FFB_MAX_STAGES][3 * FFB_N_Z];
    double Yd[3 * FFB_N_Z];
    double fd[FFB_N_Z];
    double ra[FFB_N_Z];
    double P[FFB_N_Z * FFB_N_Z]; /* C0 + hg K0 for the current W */
    int f0_valid;
} ffb_integ_scratch;

/* Name of a method, or NULL for an unknown id. */
const char *ffb_method_name(int method);

/* 1 when the method has an embedded error estimate (needed by error control). */
int ffb_method_has_error_estimate(int method);

/* Checks the memory part of a restored state (the settings are checked against the variable
 * table's ranges by the caller): flags 0/1, counters >= 0, every real finite, statistics
 * >= 0, pivot indices in range (piv[k] in k..N_Z-1 while the factorization is valid, which makes
 * the row interchanges a permutation), the spare slot 0. Returns NULL or why not (in buf). */
const char *ffb_integ_state_check(const ffb_integ_state *st, char *buf, size_t n);

/* Marks the frozen Jacobian stale (e.g. after a parameter or formulation change). */
void ffb_integ_invalidate(ffb_integ_state *st);

/* Evaluates the accelerations zdd = M(x)^-1 f(x, tau) (Ms is scratch, NZ*NZ).
 * Returns an FFB_INTEG_* code. */
int ffb_accelerations(ffb_model_work *mw, int form, const double *x, const double *tau,
                      const double *p, double *Ms, double *zdd);

/* Advances x over H > 0 with tau constant. On success returns FFB_INTEG_OK and x holds the new
 * state. On failure x holds the last completed substep, *t_done the time advanced (0 <= t_done
 * < H) and msg a description. */
int ffb_integ_advance(ffb_integ_state *st, ffb_integ_scratch *sc, ffb_model_work *mw, int form,
                      const double *p, const double *tau, double *x, double H, double *t_done,
                      char *msg, size_t msg_len);

#endif /* FFB_INTEGRATOR_H */
