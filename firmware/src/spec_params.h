/* spec_params: the spec's tunables as a table the firmware can walk (PARAM_LIST, the EEPROM
 * image, HELLO.param_hash).
 *
 * SPEC_PARAM_TABLE(X) calls X(NAME, kind) for each tunable in id order (kind 0 float, 1 int);
 * NAME pastes into the generated macros KAPPA_PARAM_<NAME>, KAPPA_<NAME>_MIN/_MAX/_DEFAULT.
 * Generated code that provides KAPPA_PARAM_TABLE(X) in kappa_config.h is used as is; for
 * generated code without it, the table of codegen.spec.standard_tunables (the tunables of every
 * built-in spec) stands in, and the count check below catches a spec that has others. */
#ifndef KAPPA_SPEC_PARAMS_H
#define KAPPA_SPEC_PARAMS_H

#include "kappa_config.h"

#ifdef KAPPA_PARAM_TABLE
#define SPEC_PARAM_TABLE(X) KAPPA_PARAM_TABLE(X)
#else
#define SPEC_PARAM_TABLE(X) \
    X(PREDICTION_TIME, 0) \
    X(OBSERVER_EPS, 0) \
    X(TORQUE_LIMIT, 0) \
    X(CONTROL_WEIGHT, 0) \
    X(SAMPLE_TIME, 0) \
    X(REFERENCE_MODE, 1) \
    X(REFERENCE_AMPLITUDE, 0) \
    X(REFERENCE_FREQUENCY, 0)
#endif

#define SPEC_PARAM_ONE(name, kind) +1
_Static_assert((0 SPEC_PARAM_TABLE(SPEC_PARAM_ONE)) == KAPPA_PARAM_COUNT,
               "the spec's tunables differ from the standard table: regenerate with KAPPA_PARAM_TABLE");
#undef SPEC_PARAM_ONE

#endif
