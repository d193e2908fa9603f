/* Declarations of pnmpc's batched step (see pnmpc_rti.c). */
#ifndef PNMPC_RTI_H_
#define PNMPC_RTI_H_

#include "acados_solver_@MODEL@.h"

int custom_update_init_function(@MODEL@_solver_capsule *capsule);
int custom_update_function(@MODEL@_solver_capsule *capsule, double *data, int data_len);
int custom_update_terminate_function(@MODEL@_solver_capsule *capsule);

#endif
