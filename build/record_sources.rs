// The one list of the sources that never make a run record, included (not a
// module) by build.rs, which leaves them out of the record build id (and
// hashes the list itself), by src/checkpoint.rs, and by
// tests/suite/architecture.rs, which checks it.

/// Source paths (from the package root; a trailing `/` is a whole
/// directory) that only read run records, never make one: the checks and
/// fits of the analysis, the calibration, the theory (but its numeric
/// core and error type, which the fitting core uses), the charts and the
/// command line.
/// The record build id ([`build_id`]) hashes every other file under src/,
/// so a change to these keeps the finished runs of a validation.
/// `every_record_source_leaves_the_excluded_modules_alone`
/// (tests/suite/architecture.rs) fails when another source names one.
pub const NOT_IN_RECORDS: &[&str] = &[
    "src/bin/",
    "src/calibrate/",
    "src/compare/analysis.rs",
    "src/compare/convergence.rs",
    "src/compare/ensemble.rs",
    "src/compare/error_time.rs",
    "src/compare/golden.rs",
    "src/compare/layer_run.rs",
    "src/compare/quantity.rs",
    "src/compare/relax.rs",
    "src/compare/validation.rs",
    "src/plot.rs",
    "src/theory/cli.rs",
    "src/theory/convergence.rs",
    "src/theory/fit.rs",
    "src/theory/homogeneous.rs",
    "src/theory/layer.rs",
    "src/theory/mod.rs",
    "src/theory/model.rs",
    "src/theory/params.rs",
    "src/theory/transient.rs",
];

/// Is `path` (from the package root, `/`-separated) one of
/// [`NOT_IN_RECORDS`] or inside one of its directories?
pub fn not_in_records(path: &str) -> bool {
    NOT_IN_RECORDS.iter().any(|x| {
        if x.ends_with('/') {
            path.starts_with(x)
        } else {
            path == *x
        }
    })
}
