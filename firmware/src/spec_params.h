/* spec_params: the spec's tunables as a table the firmware can walk (PARAM_LIST, the EEPROM
 * image, HELLO.param_hash).
 *
 * SPEC_PARAM_TABLE(X) calls X(NAME, kind) for each tunable in id order (kind 0 float, 1 int);
 * NAME pastes into the generated macros KAPPA_PARAM_<NAME>, KAPPA_<NAME>_MIN/_MAX/_DEFAULT.
 * The table itself is generated (KAPPA_PARAM_TABLE in kappa_config.h). */
#ifndef KAPPA_SPEC_PARAMS_H
#define KAPPA_SPEC_PARAMS_H

#include "kappa_config.h"

#define SPEC_PARAM_TABLE(X) KAPPA_PARAM_TABLE(X)

#endif
