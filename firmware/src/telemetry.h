/* telemetry: the record TELEMETRY carries. Its layout is generated from the manifest's
 * `telemetry` fields (codegen/manifest.py telemetry_fields) into kappa_config.h, the same list
 * the host decodes by. */
#ifndef KAPPA_TELEMETRY_H
#define KAPPA_TELEMETRY_H

#include "kappa_config.h"

typedef kappa_telemetry_record_t telemetry_record_t;
#define TELEMETRY_FIELD_COUNT KAPPA_TELEMETRY_FIELD_COUNT

#endif
