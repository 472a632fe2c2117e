/*
 * rtm_daqp_shim.c -- the entry points of DAQP's equality elimination (eq_elim.c)
 * and mixed-integer presolve (presolve.c) that utils.c calls, for a workspace
 * that uses neither: eq_reduction is off (DAQP_EQ_REDUCTION_OFF, so daqp_eq_wanted
 * is 0 and daqp_eq_update is never reached), work->eq stays NULL (restore and
 * deactivate have nothing to do, as in eq_elim.c) and there are no binary
 * constraints (work->bnb is NULL, so daqp_presolve is never reached). Those two
 * files allocate; leaving them out keeps the controller allocation-free and
 * small. Compiled with the controller's DAQP renaming header like DAQP's files.
 */
#include "rtm_internal.h"

#if RTM_QP_DAQP
#include "utils.h"
#include "presolve.h"

int daqp_eq_wanted(const DAQPWorkspace *work, const DAQPProblem *qp, const int mask)
{
    (void)work; (void)qp; (void)mask;
    return 0;
}

int daqp_eq_update(DAQPWorkspace *work, DAQPProblem *qp, int mask,
                   int (*update_ldp)(int, DAQPWorkspace *, DAQPProblem *))
{
    (void)work; (void)qp; (void)mask; (void)update_ldp;
    return DAQP_EXIT_UNSUPPORTED;
}

void daqp_eq_deactivate(DAQPWorkspace *work) { (void)work; }

void daqp_eq_restore(DAQPWorkspace *work) { (void)work; }

DAQPProblem *daqp_presolve(DAQPWorkspace *work, DAQPProblem *qp)
{
    (void)work;
    return qp;
}
#endif
