"""File names and schema versions of the results folders (docs/results-schema.md)."""

from __future__ import annotations

__all__ = ["RESULTS", "PROVENANCE", "STUDY", "RIG", "SENSITIVITY_JSON", "VALIDATION_JSON", "SAMPLES_PARQUET",
           "SAMPLES_CSV", "ALLOCATION_JSON", "DIFF_JSON", "DISTRIBUTIONS", "SCHEMA_VERSION"]

RESULTS = "results.json"
PROVENANCE = "provenance.json"
STUDY = "study.toml"
RIG = "rig.toml"
SAMPLES_PARQUET = "samples.parquet"
SAMPLES_CSV = "samples.csv"
SENSITIVITY_JSON = "sensitivity.json"
VALIDATION_JSON = "validation.json"
ALLOCATION_JSON = "allocation.json"
DIFF_JSON = "diff.json"
DISTRIBUTIONS = "distributions.json.gz"

#: Schema version of each result file; bumped whenever a key is renamed or removed.
SCHEMA_VERSION = {
    RESULTS: 2,
    SENSITIVITY_JSON: 2,
    VALIDATION_JSON: 3,
    ALLOCATION_JSON: 1,
    DIFF_JSON: 1,
    DISTRIBUTIONS: 1,
}
