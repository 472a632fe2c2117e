/*
 * rtm_linsys.h -- a dense linear-system solver for OSQP's ADMM step on the
 * condensed QP (used instead of QDLDL when generated with linsys="dense").
 *
 * OSQP solves, at every ADMM iteration, the quasi-definite KKT system
 *     [P + sigma I   A'          ] [x]   [b_x]
 *     [A             -diag(1/rho)] [v] = [b_z]
 * and wants back x and z = b_z + v / rho = A x. The condensed QP has a dense
 * P (nz x nz) and dense rows in A, so the sparse LDL' of the (nz + m)-sized
 * KKT matrix costs about as much as a dense one at ~10 instructions per flop.
 * Eliminating v gives the nz x nz positive definite system
 *     (P + sigma I + A' diag(rho) A) x = b_x + A' diag(rho) b_z,
 * factorised by a dense Cholesky once per matrix or rho update; each
 * iteration is then two triangular solves and two products with A.
 *
 * The struct starts with OSQP's LinSysSolver, so OSQP calls it through the
 * workspace's linsys_solver pointer like its own solvers. Storage is static
 * and sized at generation time (rtm_linsys.c).
 */
#ifndef RTM_LINSYS_H
#define RTM_LINSYS_H

#include <stdint.h>
#include "types.h"
#include "algebra_impl.h"

typedef struct {
    LinSysSolver base;         /* first member: OSQP casts the pointer */
    OSQPSolver *owner;         /* the workspace whose (scaled) P, A, rho_vec are factorised */
    OSQPInt n, m;
    OSQPFloat *L;              /* n x n, row-major: lower Cholesky factor of the reduced matrix */
    OSQPFloat *dinv;           /* n: 1 / L_ii */
    OSQPFloat *rho;            /* m: the rho of each row, as in the factor */
    /* A by rows in profile form: row r holds columns [c0[r], c1[r]) densely at prof + off[r]
     * (the condensed rows are contiguous column ranges); pos[p] = where CSC entry p goes.
     * The index tables are generated (flash); prof gets A's values at each factorisation. */
    OSQPFloat *prof;
    const int32_t *c0, *c1, *off, *pos;
    int have_rho;              /* rho loaded (RTM(init)'s osqp_update_rho does it first) */
    int factored;              /* 1 factorised, 0 not yet, -1 failed (not positive definite) */
} rtm_dense_linsys;

#endif
