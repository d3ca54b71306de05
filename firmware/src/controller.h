/*
 * controller.h: the generated controller this build runs. By default the float32 one
 * (kappa_controller.h); with `make NUMERIC=fixed` the fixed-point one (kappa_controller_fixed.h,
 * from `kappa generate --numeric fixed`), which has the same float API plus kappa_step_q on Q
 * integers. HELLO reports which (KAPPA_NUMERIC_CODE).
 */
#ifndef CONTROLLER_H
#define CONTROLLER_H

#include "kappa_protocol.h"

#if defined(KAPPA_USE_FIXED) && KAPPA_USE_FIXED
#include "kappa_controller_fixed.h"
#define KAPPA_NUMERIC_CODE KAPPA_NUMERIC_FIXED   /* HELLO numeric */
#else
#include "kappa_controller.h"
#define KAPPA_NUMERIC_CODE KAPPA_NUMERIC_FLOAT
#endif

#endif /* CONTROLLER_H */
