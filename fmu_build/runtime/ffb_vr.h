/*
 * ffb_vr.h - value references of the FlexibleFiveBar FMU. fmu_build/package/build.py writes
 * modelDescription.xml from the same layout (fmu_build/interface.py); keep both in step.
 */
#ifndef FFB_VR_H
#define FFB_VR_H

/* Real parameters 0..13: the model parameter vector p in INTERFACE.md order
 * (E, J, a, b, m, L1..L5, alpha, beta, gx, gy). */
#define FFB_VR_P0 0
#define FFB_VR_Q1_START 20
#define FFB_VR_Q2_START 21
#define FFB_VR_QD1_START 22
#define FFB_VR_QD2_START 23
#define FFB_VR_TAU1 30
#define FFB_VR_TAU2 31
#define FFB_VR_Q1 40
#define FFB_VR_Q2 41
#define FFB_VR_U1 42
#define FFB_VR_UTIP 43
#define FFB_VR_XC 44
#define FFB_VR_YC 45
#define FFB_VR_QD1 50
#define FFB_VR_QD2 51
#define FFB_VR_ENERGY 60
#define FFB_VR_HMAX 70
#define FFB_VR_RESTART_DTAU 71
#define FFB_VR_TOL 72
#define FFB_VR_HMIN 73
#define FFB_VR_N_SUBSTEPS 80 /* statistics (locals): accepted substeps, rejected, Jacobians */
#define FFB_VR_N_REJECTED 81
#define FFB_VR_N_JACOBIANS 82
#define FFB_VR_U_BASE 1000  /* u[i] is FFB_VR_U_BASE + i - 1, i = 1..NU */
#define FFB_VR_UD_BASE 2000 /* ud[i] is FFB_VR_UD_BASE + i - 1 */

/* Integer parameters */
#define FFB_VR_FORMULATION 0
#define FFB_VR_METHOD 1
#define FFB_VR_JAC_INTERVAL 2
#define FFB_VR_RESTART_LEVELS 3

#endif /* FFB_VR_H */
