//! PNG plots of the validation report (plotters, bitmap backend, with the
//! DejaVu Sans font embedded so that a fresh machine needs no system fonts).

use std::path::Path;

use anyhow::Result;
use granflow::compare::analysis::LetterFits;
use granflow::compare::error_time::ErrorTimeRow;
use granflow::compare::layer_run::{self, LayerCase, UnitDFit};
use granflow::compare::quantity::{BinQuantity, StopQuantity};
use granflow::compare::suite::{RunRecord, StatKind, StatScene};
use granflow::measure::pipeline::StopRow;
use granflow::plot::{chart, register_font, Series, LAMMPS, LETTER, NATIVE, THEORY};
use granflow::theory::model::ModelParams;

use granflow::compare::validation::Validation;

fn stops_xy(
    recs: &[RunRecord],
    x: impl Fn(&StopRow) -> (f64, f64),
    y: impl Fn(&StopRow) -> (f64, f64),
) -> Vec<(f64, f64, f64)> {
    recs.iter()
        .flat_map(|r| r.stops.iter())
        .map(|s| {
            let (xv, _) = x(s);
            let (yv, ye) = y(s);
            (xv, yv, ye)
        })
        .collect()
}

fn e_of(q: StopQuantity) -> impl Fn(&StopRow) -> (f64, f64) {
    move |s| {
        let e = q.of(&s.result);
        (e.mean, e.err)
    }
}

/// A thick layer of the report: the first seed's record of each engine, D
/// fitted to each with the Letter's constants and unit weights (transient:
/// the calibrated prediction is `cargo xtask calibrate`), and the theory's
/// profile (y, ρ, Vx) at the native D.
pub struct LayerPlot {
    /// Scene name.
    pub name: String,
    /// First native record.
    pub native: Option<RunRecord>,
    /// First reference record.
    pub reference: Option<RunRecord>,
    /// D fitted to the native record.
    pub native_fit: Option<UnitDFit>,
    /// D fitted to the reference record.
    pub reference_fit: Option<UnitDFit>,
    /// The theory at the native D.
    pub theory: Option<Vec<(f64, f64, f64)>>,
}

impl LayerPlot {
    /// Fit D to each engine's record and solve the theory at the native D.
    pub fn new(
        name: &str,
        native: Option<&RunRecord>,
        reference: Option<&RunRecord>,
        case: LayerCase,
    ) -> Self {
        let letter = ModelParams::default();
        let fit = |r: Option<&RunRecord>| r.and_then(|r| layer_run::fit_d_unit(&letter, r, case));
        let (native_fit, reference_fit) = (fit(native), fit(reference));
        let theory = native
            .zip(native_fit)
            .and_then(|(r, f)| layer_run::theory_profile(&letter, r, case, f.d));
        LayerPlot {
            name: name.into(),
            native: native.cloned(),
            reference: reference.cloned(),
            native_fit,
            reference_fit,
            theory,
        }
    }
}

/// Render one chart into `out` under `name` and note the file.
fn save(
    out: &Path,
    files: &mut Vec<String>,
    name: &str,
    f: &dyn Fn(&Path) -> Result<()>,
) -> Result<()> {
    f(&out.join(name))?;
    files.push(name.to_string());
    Ok(())
}

/// The fits of a ramp scene, if any.
type SceneFits<'a> = Option<&'a (String, LetterFits, LetterFits)>;

/// Write every plot; returns the file names.
pub fn write_all(
    out: &Path,
    o: &Validation,
    etime: &[ErrorTimeRow],
    layers: &[LayerPlot],
) -> Result<Vec<String>> {
    register_font()?;
    let mut files = Vec::new();
    for (sc, native, reference) in o.stat.iter().filter(|(s, _, _)| s.kind == StatKind::Ramp) {
        let fits = o.fits.iter().find(|f| f.0 == sc.name);
        let model = fits.map(|f| (f.1.model(), f.1.model_source()));
        let model = model.unwrap_or((Default::default(), "the Letter's F (no fits)"));
        rho_delta_plot(out, &mut files, sc, native, reference, model)?;
        q_plots(out, &mut files, sc, native, reference, fits)?;
        stress_rate_plot(out, &mut files, sc, native, reference, fits)?;
        nu_plot(out, &mut files, sc, native, reference)?;
    }
    for layer in layers {
        layer_profile_plots(out, &mut files, layer)?;
    }
    error_time_plots(out, &mut files, etime)?;
    Ok(files)
}

/// ρ against δ of both engines with the fitted F's fluid branch.
fn rho_delta_plot(
    out: &Path,
    files: &mut Vec<String>,
    sc: &StatScene,
    native: &[RunRecord],
    reference: &[RunRecord],
    (model, source): (ModelParams, &str),
) -> Result<()> {
    let theory: Vec<(f64, f64, f64)> = (0..=200)
        .map(|k| {
            let d = 0.1 + 0.4 * k as f64 / 200.0;
            (d, model.roots(d).minus.unwrap_or(f64::NAN), 0.0)
        })
        .collect();
    let rho_delta = vec![
        Series {
            label: "native".into(),
            color: NATIVE,
            points: stops_xy(native, |s| (s.delta_set, 0.0), e_of(StopQuantity::Rho)),
            line: false,
        },
        Series {
            label: "LAMMPS".into(),
            color: LAMMPS,
            points: stops_xy(
                reference,
                |s| (s.delta_set + 0.004, 0.0),
                e_of(StopQuantity::Rho),
            ),
            line: false,
        },
        Series {
            label: format!("theory: fluid branch of {source} (native)"),
            color: THEORY,
            points: theory,
            line: true,
        },
    ];
    save(out, files, &format!("{}-rho-delta.png", sc.name), &|p| {
        chart(
            p,
            &format!("{}: ρ against δ (up and down ramps)", sc.name),
            "δ (imposed)",
            "ρ",
            &rho_delta,
            false,
        )
    })?;
    Ok(())
}

/// q, q_x and q_y against ρ with the Letter's and the fitted powers.
fn q_plots(
    out: &Path,
    files: &mut Vec<String>,
    sc: &StatScene,
    native: &[RunRecord],
    reference: &[RunRecord],
    fits: SceneFits,
) -> Result<()> {
    let letter = |f: &dyn Fn(f64) -> f64| -> Vec<(f64, f64, f64)> {
        (0..=100)
            .map(|k| {
                let r = k as f64 / 100.0;
                (r, f(r), 0.0)
            })
            .collect()
    };
    let mut q = vec![
        Series {
            label: "q native".into(),
            color: NATIVE,
            points: stops_xy(native, e_of(StopQuantity::Rho), e_of(StopQuantity::Q)),
            line: false,
        },
        Series {
            label: "q LAMMPS".into(),
            color: LAMMPS,
            points: stops_xy(reference, e_of(StopQuantity::Rho), e_of(StopQuantity::Q)),
            line: false,
        },
        Series {
            label: "Letter (1−ρ)^2.5".into(),
            color: LETTER,
            points: letter(&|r| (1.0 - r).powf(2.5)),
            line: true,
        },
    ];
    if let Some(a) = fits
        .and_then(|f| f.1.q.as_ref().ok())
        .map(|f| f.params[0].mean)
    {
        q.push(Series {
            label: format!("fit to native: (1−ρ)^{a:.2}"),
            color: NATIVE,
            points: letter(&|r| (1.0 - r).powf(a)),
            line: true,
        });
    }
    save(out, files, &format!("{}-q-rho.png", sc.name), &|p| {
        chart(p, "q = σ^f_yx / σ_yx against ρ", "ρ", "q", &q, false)
    })?;
    let qxy = vec![
        Series {
            label: "q_x native".into(),
            color: NATIVE,
            points: stops_xy(native, e_of(StopQuantity::Rho), e_of(StopQuantity::QX)),
            line: false,
        },
        Series {
            label: "q_y native".into(),
            color: THEORY,
            points: stops_xy(native, e_of(StopQuantity::Rho), e_of(StopQuantity::QY)),
            line: false,
        },
        Series {
            label: "q_x LAMMPS".into(),
            color: LAMMPS,
            points: stops_xy(reference, e_of(StopQuantity::Rho), e_of(StopQuantity::QX)),
            line: false,
        },
        Series {
            label: "Letter (1−ρ)^1.9".into(),
            color: LETTER,
            points: letter(&|r| (1.0 - r).powf(1.9)),
            line: true,
        },
    ];
    save(out, files, &format!("{}-qxy-rho.png", sc.name), &|p| {
        chart(p, "q_x, q_y against ρ", "ρ", "q", &qxy, false)
    })?;
    Ok(())
}

/// Fluid and full shear stress against strain rate with μ_f γ̇.
fn stress_rate_plot(
    out: &Path,
    files: &mut Vec<String>,
    sc: &StatScene,
    native: &[RunRecord],
    reference: &[RunRecord],
    fits: SceneFits,
) -> Result<()> {
    let sf = |recs: &[RunRecord], k: usize| -> Vec<(f64, f64, f64)> {
        recs.iter()
            .flat_map(|r| r.stops.iter())
            .map(|s| {
                let e = if k == 0 {
                    s.result.sigma_fluid[3]
                } else {
                    s.result.sigma[3]
                };
                (s.result.gamma_dot.mean, -e.mean, e.err)
            })
            .collect()
    };
    let fitted = fits.and_then(|f| f.1.mu_f_value());
    let (mu, whose) = match fitted {
        Some(mu) => (mu, "native fit"),
        None => (ModelParams::default().mu_f, "the Letter's: no fit"),
    };
    let visc = vec![
        Series {
            label: "−σ^f_yx native".into(),
            color: NATIVE,
            points: sf(native, 0),
            line: false,
        },
        Series {
            label: "−σ^f_yx LAMMPS".into(),
            color: LAMMPS,
            points: sf(reference, 0),
            line: false,
        },
        Series {
            label: "−σ_yx (full) native".into(),
            color: LETTER,
            points: sf(native, 1),
            line: false,
        },
        Series {
            label: format!("μ_f γ̇, μ_f = {mu:.1} ({whose})"),
            color: THEORY,
            points: (0..=20)
                .map(|k| {
                    let g = 0.1 * k as f64;
                    (g, mu * g, 0.0)
                })
                .collect(),
            line: true,
        },
    ];
    save(out, files, &format!("{}-stress-rate.png", sc.name), &|p| {
        chart(
            p,
            "fluid and full shear stress against strain rate",
            "γ̇",
            "−σ_yx",
            &visc,
            false,
        )
    })?;
    Ok(())
}

/// Area fraction against ρ.
fn nu_plot(
    out: &Path,
    files: &mut Vec<String>,
    sc: &StatScene,
    native: &[RunRecord],
    reference: &[RunRecord],
) -> Result<()> {
    let nu = vec![
        Series {
            label: "native".into(),
            color: NATIVE,
            points: stops_xy(native, e_of(StopQuantity::Rho), e_of(StopQuantity::Nu)),
            line: false,
        },
        Series {
            label: "LAMMPS".into(),
            color: LAMMPS,
            points: stops_xy(reference, e_of(StopQuantity::Rho), e_of(StopQuantity::Nu)),
            line: false,
        },
    ];
    save(out, files, &format!("{}-nu-rho.png", sc.name), &|p| {
        chart(p, "area fraction ν against ρ", "ρ", "ν", &nu, false)
    })?;
    Ok(())
}

/// ρ(y) and Vx(y) of a thick layer, both engines and the theory at the
/// native D.
fn layer_profile_plots(out: &Path, files: &mut Vec<String>, layer: &LayerPlot) -> Result<()> {
    let (name, native, reference) = (&layer.name, &layer.native, &layer.reference);
    let prof = |r: &Option<RunRecord>, q: BinQuantity| -> Vec<(f64, f64, f64)> {
        r.as_ref()
            .and_then(|r| r.stops.last())
            .map_or(&[][..], |s| &s.result.profile[..])
            .iter()
            .map(|b| (b.y, q.of(b).mean, q.of(b).err))
            .collect()
    };
    let theory = layer.native_fit.zip(layer.theory.as_ref()).map(|(f, t)| {
        let y0 = prof(native, BinQuantity::Rho)
            .first()
            .map(|p| p.0)
            .unwrap_or(0.0);
        (f.d, y0, t)
    });
    for (key, label) in [(BinQuantity::Rho, "ρ"), (BinQuantity::Vx, "Vx")] {
        let mut series = vec![
            Series {
                label: "native".into(),
                color: NATIVE,
                points: prof(native, key).iter().map(|p| (p.1, p.0, 0.0)).collect(),
                line: false,
            },
            Series {
                label: "LAMMPS".into(),
                color: LAMMPS,
                points: prof(reference, key)
                    .iter()
                    .map(|p| (p.1, p.0, 0.0))
                    .collect(),
                line: false,
            },
        ];
        if let Some((d, y0, t)) = &theory {
            let off = y0 - 0.5 * (t.get(1).map_or(0.0, |p| p.0));
            series.push(Series {
                label: format!("theory, D = {d:.2} fitted"),
                color: THEORY,
                points: t
                    .iter()
                    .map(|p| {
                        (
                            if key == BinQuantity::Rho { p.1 } else { p.2 },
                            p.0 + off.min(*y0),
                            0.0,
                        )
                    })
                    .collect(),
                line: true,
            });
        }
        save(out, files, &format!("{name}-{}-y.png", key.name()), &|p| {
            chart(
                p,
                &format!("{name}: {label}(y)"),
                label,
                "y",
                &series,
                false,
            )
        })?;
    }
    Ok(())
}

/// Error against wall time of ρ, per ramp scene.
fn error_time_plots(out: &Path, files: &mut Vec<String>, etime: &[ErrorTimeRow]) -> Result<()> {
    let mut scenes: Vec<&str> = etime.iter().map(|r| r.scene.as_str()).collect();
    scenes.dedup();
    for scene in scenes {
        let rows: Vec<&ErrorTimeRow> = etime
            .iter()
            .filter(|r| r.scene == scene && r.quantity == StopQuantity::Rho)
            .collect();
        let line = |label: &str, color, f: &dyn Fn(&ErrorTimeRow) -> (f64, f64)| Series {
            label: label.into(),
            color,
            points: rows
                .iter()
                .map(|r| {
                    let (x, y) = f(r);
                    (x, y, 0.0)
                })
                .collect(),
            line: true,
        };
        let s = vec![
            line("block error of one run (native)", NATIVE, &|r| {
                (r.native_wall_s, r.block_native)
            }),
            line(
                "block error of one run (LAMMPS, its wall s)",
                THEORY,
                &|r| (r.reference_wall_s, r.block_reference),
            ),
            line("seed-to-seed spread (native)", LETTER, &|r| {
                (r.native_wall_s, r.spread_native)
            }),
            line("|native − LAMMPS| of ensemble means", LAMMPS, &|r| {
                (r.native_wall_s, r.engine_diff)
            }),
        ];
        save(out, files, &format!("{scene}-error-vs-time.png"), &|p| {
            chart(
                p,
                "ρ at flowing stops: error against wall time",
                "wall seconds per run",
                "error in ρ",
                &s,
                true,
            )
        })?;
    }
    Ok(())
}
