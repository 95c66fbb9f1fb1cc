//! Validation of a parsed scene file into a [`Scene`]: every impossible value
//! is refused here, once, with the field and a fix.

use std::path::Path;

use super::file::{
    BoxFile, ContactFile, DriveFile, GrainListFile, GrainsFile, ModelName, PlateFile, SceneFile,
    StageFile, StageKind, WallsFile,
};
use super::*;

struct Ctx<'a> {
    file: &'a Path,
}

impl Ctx<'_> {
    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> Error {
        Error::SceneInvalid {
            file: self.file.to_path_buf(),
            field: field.into(),
            message: message.into(),
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be a finite number > 0, got {v}")))
        }
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<f64> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be a finite number ≥ 0, got {v}")))
        }
    }

    fn finite(&self, field: &str, v: f64) -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be finite, got {v}")))
        }
    }

    /// Refuse a height `y` whose disc of radius `r` leaves a bounded box.
    fn inside_y(&self, domain: &Domain, field: &str, y: f64, r: f64) -> Result<()> {
        if domain.periodic_y {
            return Ok(());
        }
        if y - r < domain.ylo || y + r > domain.yhi {
            Err(self.err(
                field,
                format!(
                    "y = {y} with radius {r} leaves the box y ∈ [{}, {}]; move it or enlarge box.ly",
                    domain.ylo, domain.yhi
                ),
            ))
        } else {
            Ok(())
        }
    }

    /// Convert a duration to a whole number of steps (rounded; at least 1).
    fn steps(&self, field: &str, duration: f64, dt: f64) -> Result<u64> {
        let d = self.positive(field, duration)?;
        let n = (d / dt).round();
        if n < 1.0 {
            return Err(self.err(
                field,
                format!("duration {d} is shorter than one time step dt = {dt}"),
            ));
        }
        if n > 1e15 {
            return Err(self.err(field, format!("duration {d} is {n:.3e} steps of dt = {dt:e}: too long (at most 1e15); raise dt or shorten the stage")));
        }
        Ok(n as u64)
    }
}

fn contact_params(ctx: &Ctx, prefix: &str, c: &ContactFile) -> Result<ContactParams> {
    if c.model == Some(ModelName::LiggghtsHooke) {
        return liggghts_params(ctx, prefix, c);
    }
    let liggghts_only = [
        ("youngs_modulus", c.youngs_modulus.is_some()),
        ("poisson_ratio", c.poisson_ratio.is_some()),
        ("restitution", c.restitution.is_some()),
        ("friction", c.friction.is_some()),
        (
            "characteristic_velocity",
            c.characteristic_velocity.is_some(),
        ),
        ("kt_to_kn", c.kt_to_kn.is_some()),
    ];
    if let Some((k, _)) = liggghts_only.iter().find(|(_, set)| *set) {
        return Err(ctx.err(
            format!("{prefix}.{k}"),
            "this key belongs to model = \"liggghts-hooke\"; set the model or remove the key",
        ));
    }
    let kn = ctx.positive(&format!("{prefix}.kn"), c.kn.unwrap_or(2.0e5))?;
    let kt = ctx.non_negative(&format!("{prefix}.kt"), c.kt.unwrap_or(kn * 2.0 / 7.0))?;
    let gamma_n = ctx.non_negative(&format!("{prefix}.gamma_n"), c.gamma_n.unwrap_or(50.0))?;
    let dampflag = c.dampflag.unwrap_or(true);
    let gamma_t = match (dampflag, c.gamma_t) {
        (true, Some(g)) => ctx.non_negative(&format!("{prefix}.gamma_t"), g)?,
        (true, None) => gamma_n / 2.0,
        (false, None) => 0.0,
        (false, Some(0.0)) => 0.0,
        (false, Some(_)) => {
            return Err(ctx.err(
                format!("{prefix}.gamma_t"),
                "dampflag = false sets gamma_t = 0; remove gamma_t or set dampflag = true",
            ))
        }
    };
    let mu = ctx.non_negative(&format!("{prefix}.mu"), c.mu.unwrap_or(0.5))?;
    if kt == 0.0 && gamma_t > 0.0 {
        return Err(ctx.err(
            format!("{prefix}.kt"),
            "kt = 0 with gamma_t > 0 is undefined in gran/hooke/history (the Coulomb \
             rescaling divides by kt); set gamma_t = 0 or dampflag = false",
        ));
    }
    Ok(ContactParams {
        model: ContactModel::LammpsHooke,
        kn,
        kt,
        gamma_n,
        gamma_t,
        mu,
        limit_damping: c.limit_damping.unwrap_or(false),
    })
}

/// `model = "liggghts-hooke"`: material parameters; kn… of a mean pair
/// (unit grains of unit mass) kept for reports.
fn liggghts_params(ctx: &Ctx, prefix: &str, c: &ContactFile) -> Result<ContactParams> {
    let lammps_only = [
        ("kn", c.kn.is_some()),
        ("kt", c.kt.is_some()),
        ("gamma_n", c.gamma_n.is_some()),
        ("gamma_t", c.gamma_t.is_some()),
        ("dampflag", c.dampflag.is_some()),
    ];
    if let Some((k, _)) = lammps_only.iter().find(|(_, set)| *set) {
        return Err(ctx.err(
            format!("{prefix}.{k}"),
            "model = \"liggghts-hooke\" derives kn, kt and damping from youngs_modulus, \
             poisson_ratio, restitution and characteristic_velocity; remove this key",
        ));
    }
    let need = |k: &str, v: Option<f64>| {
        v.ok_or_else(|| {
            ctx.err(
                format!("{prefix}.{k}"),
                "required by model = \"liggghts-hooke\"",
            )
        })
    };
    let y = ctx.positive(
        &format!("{prefix}.youngs_modulus"),
        need("youngs_modulus", c.youngs_modulus)?,
    )?;
    let nu = need("poisson_ratio", c.poisson_ratio)?;
    if !(0.0..0.5).contains(&nu) {
        return Err(ctx.err(
            format!("{prefix}.poisson_ratio"),
            format!("must be in [0, 0.5), got {nu}"),
        ));
    }
    let e = need("restitution", c.restitution)?;
    if !(e > 0.0 && e <= 1.0) {
        return Err(ctx.err(
            format!("{prefix}.restitution"),
            format!("must be in (0, 1], got {e}"),
        ));
    }
    let v = ctx.positive(
        &format!("{prefix}.characteristic_velocity"),
        need("characteristic_velocity", c.characteristic_velocity)?,
    )?;
    let mu = match (c.friction, c.mu) {
        (Some(_), Some(_)) => {
            return Err(ctx.err(
                format!("{prefix}.mu"),
                "give either friction or mu, not both",
            ))
        }
        (Some(f), None) | (None, Some(f)) => ctx.non_negative(&format!("{prefix}.friction"), f)?,
        (None, None) => 0.5,
    };
    let material = LiggghtsMaterial {
        youngs_modulus: y,
        poisson_ratio: nu,
        restitution: e,
        characteristic_velocity: v,
        kt_to_kn: c.kt_to_kn.unwrap_or(false),
    };
    // a pair of unit grains of unit mass: R* = 1/4, m* = 1/2 (γ per meff for reports)
    let mean = material.pair(0.25, 0.5);
    Ok(ContactParams {
        model: ContactModel::LiggghtsHooke(material),
        kn: mean.kn,
        kt: mean.kt,
        gamma_n: mean.gamma_n / 0.5,
        gamma_t: mean.gamma_t / 0.5,
        mu,
        limit_damping: c.limit_damping.unwrap_or(false),
    })
}

fn drive(ctx: &Ctx, field: &str, d: &DriveFile, p_ext: Option<f64>, lx: f64) -> Result<Drive> {
    Ok(match *d {
        DriveFile::Force {
            force,
            per_delta,
            pressure,
            shear,
        } => {
            let pressure = ctx.finite(&format!("{field}.pressure"), pressure)?;
            let shear = ctx.finite(&format!("{field}.shear"), shear)?;
            let load = if pressure != 0.0 || shear != 0.0 {
                p_ext.ok_or_else(|| {
                    ctx.err(
                        format!("{field}.pressure"),
                        "`pressure`/`shear` are in units of P_ext·Lx: set p_ext at the top level",
                    )
                })? * lx
            } else {
                0.0
            };
            // each part is finite; their sum may still overflow
            let force = ctx.finite(&format!("{field}.force"), force)? + pressure * load;
            let per_delta = ctx.finite(&format!("{field}.per_delta"), per_delta)? + shear * load;
            Drive::Force {
                force: ctx.finite(&format!("{field} (force + pressure·P_ext·Lx)"), force)?,
                per_delta: ctx
                    .finite(&format!("{field} (per_delta + shear·P_ext·Lx)"), per_delta)?,
            }
        }
        DriveFile::Fixed {} => Drive::Fixed,
        DriveFile::Velocity { value } => {
            Drive::Velocity(ctx.finite(&format!("{field}.value"), value)?)
        }
    })
}

/// Largest number of stops of one ramp (each is two LAMMPS `run`s).
pub const MAX_RAMP_STOPS: usize = 100_000;

/// Largest total number of protocol steps.
pub const MAX_TOTAL_STEPS: u64 = 1_000_000_000_000_000;

fn ramp_deltas(ctx: &Ctx, field: &str, s: &StageFile) -> Result<Vec<f64>> {
    if let Some(list) = &s.deltas {
        if s.from.is_some() || s.to.is_some() || s.step.is_some() || s.back_to.is_some() {
            return Err(ctx.err(
                field,
                "give either `deltas = [...]` or `from`/`to`/`step`[/`back_to`], not both",
            ));
        }
        if list.is_empty() {
            return Err(ctx.err(format!("{field}.deltas"), "is empty"));
        }
        for (i, d) in list.iter().enumerate() {
            ctx.finite(&format!("{field}.deltas[{i}]"), *d)?;
        }
        return Ok(list.clone());
    }
    let (Some(from), Some(to), Some(step)) = (s.from, s.to, s.step) else {
        return Err(ctx.err(
            field,
            "a ramp needs `deltas = [...]` or all of `from`, `to`, `step`",
        ));
    };
    let step = ctx.positive(&format!("{field}.step"), step)?;
    let span = (ctx.finite(&format!("{field}.to"), to)?
        - ctx.finite(&format!("{field}.from"), from)?)
    .abs();
    let n = span / step;
    if (n - n.round()).abs() > 1e-6 {
        return Err(ctx.err(
            format!("{field}.step"),
            format!("|to − from| = {span} is not a multiple of step = {step}"),
        ));
    }
    let m_back = match s.back_to {
        Some(back) => (to - back).abs() / step,
        None => 0.0,
    };
    if n + m_back > MAX_RAMP_STOPS as f64 {
        return Err(ctx.err(
            format!("{field}.step"),
            format!(
                "step = {step} makes {:.3e} ramp stops, more than {MAX_RAMP_STOPS}; use a larger step",
                n + m_back + 1.0
            ),
        ));
    }
    let n = n.round() as i64;
    let sign = if to >= from { 1.0 } else { -1.0 };
    let mut out: Vec<f64> = (0..=n).map(|k| from + sign * step * k as f64).collect();
    if let Some(back) = s.back_to {
        let back_span = (to - ctx.finite(&format!("{field}.back_to"), back)?).abs();
        let m = back_span / step;
        if (m - m.round()).abs() > 1e-6 {
            return Err(ctx.err(
                format!("{field}.back_to"),
                format!("|to − back_to| = {back_span} is not a multiple of step = {step}"),
            ));
        }
        let bsign = if back >= to { 1.0 } else { -1.0 };
        out.extend((1..=m.round() as i64).map(|k| to + bsign * step * k as f64));
    }
    Ok(out)
}

fn segments(ctx: &Ctx, stages: &[StageFile], dt: f64) -> Result<Vec<Segment>> {
    if stages.is_empty() {
        return Err(ctx.err(
            "protocol",
            "no stages: add at least one [[protocol]] table, e.g. kind = \"hold\", duration = 1.0",
        ));
    }
    let mut out = Vec::new();
    for (i, s) in stages.iter().enumerate() {
        let stage = StageCommon::new(ctx, i, s)?;
        match s.kind {
            StageKind::Settle => out.push(single_segment(ctx, &stage, s, SegmentKind::Settle, dt)?),
            StageKind::Hold => out.push(single_segment(ctx, &stage, s, SegmentKind::Record, dt)?),
            StageKind::Ramp => ramp_segments(ctx, &stage, s, dt, &mut out)?,
        }
    }
    Ok(out)
}

/// What every stage's segments share: its index, field name and cadences.
struct StageCommon {
    index: usize,
    field: String,
    thermo_every: u64,
    dump_every: u64,
    burst: Option<(u64, u64)>,
}

impl StageCommon {
    fn new(ctx: &Ctx, index: usize, s: &StageFile) -> Result<Self> {
        let field = format!("protocol[{index}]");
        let dump_every = s.dump_every.unwrap_or(0);
        let burst = match s.burst {
            None => None,
            Some([frames, spacing]) => {
                let span = (frames.saturating_sub(1)).checked_mul(spacing);
                if frames < 2 || spacing == 0 || span.is_none_or(|s| s >= dump_every) {
                    return Err(ctx.err(
                        format!("{field}.burst"),
                        format!(
                            "burst = [frames, spacing] needs frames ≥ 2, spacing ≥ 1 and (frames − 1)·spacing < dump_every = {dump_every}"
                        ),
                    ));
                }
                Some((frames, spacing))
            }
        };
        Ok(Self {
            index,
            field,
            thermo_every: s.thermo_every.unwrap_or(1000).max(1),
            dump_every,
            burst,
        })
    }
}

/// A settle or hold stage: one segment.
fn single_segment(
    ctx: &Ctx,
    stage: &StageCommon,
    s: &StageFile,
    kind: SegmentKind,
    dt: f64,
) -> Result<Segment> {
    let field = &stage.field;
    let ramp_keys = [
        s.deltas.is_some(),
        s.from.is_some(),
        s.to.is_some(),
        s.step.is_some(),
        s.back_to.is_some(),
        s.settle.is_some(),
        s.record.is_some(),
    ];
    if ramp_keys.into_iter().any(|k| k) {
        return Err(ctx.err(
            field,
            "ramp keys (deltas/from/to/step/back_to/settle/record) only belong to kind = \"ramp\"",
        ));
    }
    let duration = s
        .duration
        .ok_or_else(|| ctx.err(format!("{field}.duration"), "missing"))?;
    Ok(Segment {
        stage: stage.index,
        stop: None,
        kind,
        delta: ctx.finite(&format!("{field}.delta"), s.delta.unwrap_or(0.0))?,
        steps: ctx.steps(&format!("{field}.duration"), duration, dt)?,
        burst: stage.burst,
        dump_every: if kind == SegmentKind::Settle {
            0
        } else {
            stage.dump_every
        },
        thermo_every: stage.thermo_every,
    })
}

/// A ramp stage: per stop a settle segment (unless `settle = 0`) and a
/// record segment, appended to `out`.
fn ramp_segments(
    ctx: &Ctx,
    stage: &StageCommon,
    s: &StageFile,
    dt: f64,
    out: &mut Vec<Segment>,
) -> Result<()> {
    let field = &stage.field;
    if s.duration.is_some() || s.delta.is_some() {
        return Err(ctx.err(
            field,
            "a ramp has `settle` and `record` per stop, not `duration`/`delta`",
        ));
    }
    let deltas = ramp_deltas(ctx, field, s)?;
    let settle = s
        .settle
        .ok_or_else(|| ctx.err(format!("{field}.settle"), "missing"))?;
    let record = s
        .record
        .ok_or_else(|| ctx.err(format!("{field}.record"), "missing"))?;
    // settle = 0: record right after the step in δ (relaxation runs)
    let settle_steps = if settle == 0.0 {
        0
    } else {
        ctx.steps(&format!("{field}.settle"), settle, dt)?
    };
    let record_steps = ctx.steps(&format!("{field}.record"), record, dt)?;
    for (k, &delta) in deltas.iter().enumerate() {
        if settle_steps > 0 {
            out.push(Segment {
                stage: stage.index,
                stop: Some(k),
                kind: SegmentKind::Settle,
                delta,
                steps: settle_steps,
                dump_every: 0,
                burst: None,
                thermo_every: stage.thermo_every,
            });
        }
        out.push(Segment {
            stage: stage.index,
            stop: Some(k),
            kind: SegmentKind::Record,
            delta,
            steps: record_steps,
            dump_every: stage.dump_every,
            burst: stage.burst,
            thermo_every: stage.thermo_every,
        });
    }
    Ok(())
}

/// Validate a parsed scene file. `path` is used in error messages.
pub fn validate(raw: SceneFile, path: &Path) -> Result<Scene> {
    let ctx = Ctx { file: path };
    let dt = ctx.positive("dt", raw.dt)?;
    let domain = domain(&ctx, &raw.domain)?;
    let p_ext = match raw.p_ext {
        // the plates' `pressure`/`shear` are in units of P_ext·Lx and δ is
        // −σ_yx / P_ext: zero would make both meaningless
        Some(p) => Some(ctx.positive("p_ext", p)?),
        None => None,
    };
    let contact = contact_params(&ctx, "contact", &raw.contact)?;
    let gravity = match &raw.gravity {
        Some(g) => Some(ctx.non_negative("gravity.g", g.g.unwrap_or(1.0))?),
        None => None,
    };
    let (mean_d, density) = density(&ctx, raw.grains.as_ref())?;
    let walls = walls(&ctx, raw.walls.as_ref(), &domain, contact)?;
    let mut plates = plates(&ctx, &raw.plates, &domain, density, p_ext)?;
    let band = placement_band(&domain, walls.as_ref(), &plates);
    let grains = match raw.grains.as_ref() {
        Some(g) if g.state.is_some() => {
            state_grains(&ctx, g, raw.seed, &domain, mean_d, &mut plates)?
        }
        g => grains(&ctx, g, &domain, mean_d, band)?,
    };
    let skin = ctx.positive("neighbor.skin", raw.neighbor.skin.unwrap_or(0.3 * mean_d))?;
    let segments = segments(&ctx, &raw.protocol, dt)?;
    let total_steps = segments.iter().fold(0u64, |a, s| a.saturating_add(s.steps));
    if total_steps > MAX_TOTAL_STEPS {
        return Err(ctx.err(
            "protocol",
            format!("{total_steps} steps in total exceed {MAX_TOTAL_STEPS}; shorten the stages or raise dt"),
        ));
    }
    let name = raw.name.clone().unwrap_or_else(|| {
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scene".into())
    });
    let scene = Scene {
        name,
        source: path.to_path_buf(),
        dt,
        seed: raw.seed,
        domain,
        grains,
        density,
        contact,
        gravity,
        walls,
        plates,
        segments,
        dump_contacts: raw.output.contacts.unwrap_or(true),
        p_ext,
        contact_values: contact_values(&ctx, raw.output.contact_values, &contact)?,
        skin,
    };
    check_combinations(&ctx, &scene)?;
    check_timestep(&ctx, &scene, raw.allow_large_dt)?;
    Ok(scene)
}

/// `[box]`.
fn domain(ctx: &Ctx, b: &BoxFile) -> Result<Domain> {
    let lx = ctx.positive("box.lx", b.lx)?;
    let ly = ctx.positive("box.ly", b.ly)?;
    let ylo = ctx.finite("box.ylo", b.ylo)?;
    Ok(Domain {
        lx,
        ylo,
        yhi: ylo + ly,
        periodic_y: b.periodic_y,
    })
}

/// The mean diameter and the grain density: either given, or from the mass
/// of a mean grain.
fn density(ctx: &Ctx, g: Option<&GrainsFile>) -> Result<(f64, f64)> {
    let mean_d = match g {
        Some(g) => ctx.positive("grains.diameter", g.diameter.unwrap_or(1.0))?,
        None => 1.0,
    };
    let density = match g.map(|g| (g.density, g.mass)) {
        Some((Some(_), Some(_))) => {
            return Err(ctx.err("grains.mass", "give `density` or `mass`, not both"))
        }
        Some((Some(rho), None)) => ctx.positive("grains.density", rho)?,
        Some((None, Some(m))) => {
            ctx.positive("grains.mass", m)? / crate::math::grain_volume(mean_d / 2.0)
        }
        _ => 1.0 / crate::math::grain_volume(mean_d / 2.0),
    };
    Ok((mean_d, density))
}

/// `[walls]`.
fn walls(
    ctx: &Ctx,
    w: Option<&WallsFile>,
    domain: &Domain,
    contact: ContactParams,
) -> Result<Option<Walls>> {
    let Some(w) = w else {
        return Ok(None);
    };
    if domain.periodic_y {
        return Err(ctx.err("walls", "walls need a bounded y: remove box.periodic_y"));
    }
    let wc = match &w.contact {
        Some(c) => contact_params(ctx, "walls.contact", c)?,
        None => contact,
    };
    if wc.model != ContactModel::LammpsHooke || contact.model != ContactModel::LammpsHooke {
        return Err(ctx.err(
            "walls",
            "flat walls are implemented for the gran/hooke/history model only; with \
             model = \"liggghts-hooke\" use a rough plate instead",
        ));
    }
    for (name, v) in [("walls.ylo", w.ylo), ("walls.yhi", w.yhi)] {
        if let Some(y) = v {
            ctx.finite(name, y)?;
            if y < domain.ylo || y > domain.yhi {
                return Err(ctx.err(
                    name,
                    format!(
                        "wall at {y} is outside the box [{}, {}]",
                        domain.ylo, domain.yhi
                    ),
                ));
            }
        }
    }
    if w.ylo.is_none() && w.yhi.is_none() {
        return Err(ctx.err("walls", "give ylo and/or yhi"));
    }
    if let (Some(a), Some(b)) = (w.ylo, w.yhi) {
        if a >= b {
            return Err(ctx.err("walls.yhi", format!("yhi = {b} must exceed ylo = {a}")));
        }
    }
    Ok(Some(Walls {
        ylo: w.ylo,
        yhi: w.yhi,
        contact: wc,
    }))
}

/// `[[plates]]`, each checked against the ones before it.
fn plates(
    ctx: &Ctx,
    raw: &[PlateFile],
    domain: &Domain,
    density: f64,
    p_ext: Option<f64>,
) -> Result<Vec<Plate>> {
    if domain.periodic_y && !raw.is_empty() {
        return Err(ctx.err("plates", "plates need a bounded y: remove box.periodic_y"));
    }
    let mut plates: Vec<Plate> = Vec::new();
    for (i, p) in raw.iter().enumerate() {
        let plate = plate(
            ctx,
            &format!("plates[{i}]"),
            p,
            domain,
            density,
            p_ext,
            &plates,
        )?;
        plates.push(plate);
    }
    Ok(plates)
}

/// One plate `f` (= `plates[i]`); `earlier` are the plates validated before it.
fn plate(
    ctx: &Ctx,
    f: &str,
    p: &PlateFile,
    domain: &Domain,
    density: f64,
    p_ext: Option<f64>,
    earlier: &[Plate],
) -> Result<Plate> {
    let lx = domain.lx;
    let diameter = ctx.positive(&format!("{f}.diameter"), p.diameter)?;
    let spacing = ctx.positive(&format!("{f}.spacing"), p.spacing.unwrap_or(diameter))?;
    let n = lx / spacing;
    if n > MAX_GRAINS as f64 {
        return Err(ctx.err(
            format!("{f}.spacing"),
            format!("lx / spacing = {n:e} plate grains exceed the limit of {MAX_GRAINS}; enlarge the spacing"),
        ));
    }
    if (n - n.round()).abs() > 1e-9 * n.max(1.0) || n.round() < 1.0 {
        return Err(ctx.err(
            format!("{f}.spacing"),
            format!(
                "box.lx = {lx} must be a whole multiple of the spacing {spacing} (periodic chain)"
            ),
        ));
    }
    let radius = diameter / 2.0;
    let y = ctx.finite(&format!("{f}.y"), p.y)?;
    ctx.inside_y(domain, &format!("{f}.y"), y, radius)?;
    if earlier.iter().any(|q| q.name == p.name) {
        return Err(ctx.err(
            format!("{f}.name"),
            format!("duplicate plate name {:?}", p.name),
        ));
    }
    let id = super::deck_id(&p.name);
    if let Some(q) = earlier.iter().find(|q| super::deck_id(&q.name) == id) {
        return Err(ctx.err(
            format!("{f}.name"),
            format!(
                "plate names {:?} and {:?} both become the reference decks' group `plate_{id}` \
                 (letters and digits are kept, every other character becomes `_`): rename one",
                q.name, p.name
            ),
        ));
    }
    for q in earlier {
        if (q.y - y).abs() < q.radius + radius {
            return Err(ctx.err(
                format!("{f}.y"),
                format!("plate {:?} overlaps plate {:?}: their centre lines are {} apart, less than the sum of radii {}", p.name, q.name, (q.y - y).abs(), q.radius + radius),
            ));
        }
    }
    let grain_mass = match p.grain_mass {
        Some(m) => ctx.positive(&format!("{f}.grain_mass"), m)?,
        None => density * crate::math::grain_volume(radius),
    };
    Ok(Plate {
        name: p.name.clone(),
        y,
        radius,
        spacing,
        count: n.round() as usize,
        grain_mass,
        drive: [
            drive(ctx, &format!("{f}.drive_x"), &p.drive_x, p_ext, lx)?,
            drive(ctx, &format!("{f}.drive_y"), &p.drive_y, p_ext, lx)?,
        ],
        start: None,
    })
}

/// The default placement band of generated grains: between the plates /
/// walls, else the box. The lowest plate bounds the band from below and the
/// highest from above; a single plate bounds the side of the box it sits in.
fn placement_band(domain: &Domain, walls: Option<&Walls>, plates: &[Plate]) -> [f64; 2] {
    let mut band = [domain.ylo, domain.yhi];
    if let Some(w) = walls {
        if let Some(a) = w.ylo {
            band[0] = band[0].max(a);
        }
        if let Some(b) = w.yhi {
            band[1] = band[1].min(b);
        }
    }
    let mid = 0.5 * (domain.ylo + domain.yhi);
    let lowest = plates.iter().min_by(|a, b| a.y.total_cmp(&b.y));
    let highest = plates.iter().max_by(|a, b| a.y.total_cmp(&b.y));
    if let Some(lo) = lowest.filter(|p| plates.len() >= 2 || p.y < mid) {
        band[0] = band[0].max(lo.y + lo.radius);
    }
    if let Some(hi) = highest.filter(|p| plates.len() >= 2 || p.y >= mid) {
        band[1] = band[1].min(hi.y - hi.radius);
    }
    band
}

/// `[grains]`: listed (`[[grains.list]]` or `grains.data`) or generated.
fn grains(
    ctx: &Ctx,
    g: Option<&GrainsFile>,
    domain: &Domain,
    mean_d: f64,
    band: [f64; 2],
) -> Result<GrainSet> {
    match g {
        None => Ok(GrainSet::Listed(Vec::new())),
        Some(g) if !g.list.is_empty() || g.data.is_some() => listed_grains(ctx, g, domain, mean_d),
        Some(g) => generated_grains(ctx, g, domain, mean_d, band),
    }
}

/// `grains.state`: free grains and every plate's grains from one data file
/// (`{seed}` in its path replaced by the seed). The file must be of this
/// scene: its box, `count`, the diameters' range and every plate's count and
/// diameter are checked, so that a state written for another scene is
/// refused rather than run.
fn state_grains(
    ctx: &Ctx,
    g: &GrainsFile,
    seed: u64,
    domain: &Domain,
    mean_d: f64,
    plates: &mut [Plate],
) -> Result<GrainSet> {
    let name = g.state.as_deref().unwrap_or_default();
    if !g.list.is_empty() || g.data.is_some() || g.packing.is_some() {
        return Err(ctx.err(
            "grains.state",
            "a state gives every grain: drop [[grains.list]], `grains.data` and `grains.packing`",
        ));
    }
    let file = ctx
        .file
        .parent()
        .unwrap_or(Path::new("."))
        .join(name.replace("{seed}", &seed.to_string()));
    let st = StateFile {
        ctx,
        file: &file,
        tol: 1e-12 * mean_d,
    };
    let data = st.read(domain, plates.len())?;
    let free = st.free_grains(&data, g, mean_d)?;
    for (k, p) in plates.iter_mut().enumerate() {
        p.start = Some(st.plate_start(&data, k, p)?);
    }
    Ok(GrainSet::Listed(listed_entries(
        ctx, &free, domain, mean_d,
    )?))
}

/// A scene's `grains.state` file: every error names it.
struct StateFile<'a> {
    ctx: &'a Ctx<'a>,
    file: &'a Path,
    /// How far a written diameter may lie from the scene's (its rounding).
    tol: f64,
}

impl StateFile<'_> {
    fn bad(&self, m: String) -> Error {
        self.ctx
            .err("grains.state", format!("{}: {m}", self.file.display()))
    }

    /// The data file, with the scene's box and atom types 1 (free) to
    /// 1 + `plates`.
    fn read(&self, domain: &Domain, plates: usize) -> Result<crate::reference::datafile::DataFile> {
        let data = crate::reference::datafile::read_atoms(self.file).map_err(|m| {
            self.bad(format!(
                "{m} (write a state with `granflow run SCENE --out DIR --state-out FILE`)"
            ))
        })?;
        for (axis, got, want) in [
            ("x", data.x, [0.0, domain.lx]),
            ("y", data.y, [domain.ylo, domain.yhi]),
        ] {
            if got.is_some_and(|b| b != want) {
                return Err(self.bad(format!(
                    "its box along {axis} is {:?}, the scene's {want:?}: the state was written for \
                     another scene",
                    got.unwrap_or_default()
                )));
            }
        }
        if let Some(a) = data
            .atoms
            .iter()
            .find(|a| a.kind == 0 || a.kind > 1 + plates as u64)
        {
            return Err(self.bad(format!(
                "atom {} has type {}; this scene has types 1 (free) to {} (its plates)",
                a.id,
                a.kind,
                1 + plates
            )));
        }
        Ok(data)
    }

    /// The free grains (type 1): as many as `grains.count` says, if it
    /// says, each of a diameter in the scene's d(1 ± Δr/2).
    fn free_grains(
        &self,
        data: &crate::reference::datafile::DataFile,
        g: &GrainsFile,
        mean_d: f64,
    ) -> Result<Vec<GrainListFile>> {
        let free: Vec<GrainListFile> = data
            .atoms
            .iter()
            .filter(|a| a.kind == 1)
            .map(crate::reference::datafile::grain_entry)
            .collect();
        if let Some(n) = g.count.filter(|&n| n != free.len()) {
            return Err(self.bad(format!(
                "it holds {} free grains (type 1), `grains.count` says {n}",
                free.len()
            )));
        }
        let width = g.width.unwrap_or(0.2);
        let (lo, hi) = (mean_d * (1.0 - width / 2.0), mean_d * (1.0 + width / 2.0));
        let tol = self.tol;
        if let Some((i, e)) = free.iter().enumerate().find(|(_, e)| {
            let d = e.diameter.unwrap_or(mean_d);
            !(lo - tol..=hi + tol).contains(&d)
        }) {
            return Err(self.bad(format!(
                "free grain {} has diameter {:?}, outside the scene's d(1 ± Δr/2) = [{lo}, {hi}]",
                i + 1,
                e.diameter.unwrap_or(mean_d)
            )));
        }
        Ok(free)
    }

    /// Plate `k`'s grains (type 2 + k) where the state left them: as many
    /// as the plate has, of its diameter (within the file's `tol`), finite.
    fn plate_start(
        &self,
        data: &crate::reference::datafile::DataFile,
        k: usize,
        p: &Plate,
    ) -> Result<Vec<GrainInit>> {
        let ctx = self.ctx;
        let kind = 2 + k as u64;
        let atoms: Vec<_> = data.atoms.iter().filter(|a| a.kind == kind).collect();
        if atoms.len() != p.count {
            return Err(self.bad(format!(
                "it holds {} atoms of type {kind}, plate {:?} has {} grains",
                atoms.len(),
                p.name,
                p.count
            )));
        }
        let mut start = Vec::with_capacity(atoms.len());
        for a in atoms {
            if (a.diameter - 2.0 * p.radius).abs() > self.tol {
                return Err(self.bad(format!(
                    "atom {} (plate {:?}) has diameter {:?}, the plate's grains {:?}",
                    a.id,
                    p.name,
                    a.diameter,
                    2.0 * p.radius
                )));
            }
            let f = format!("plates[{k}] grain {}", a.id);
            start.push(GrainInit {
                x: [
                    ctx.finite(&format!("{f}.x"), a.x[0])?,
                    ctx.finite(&format!("{f}.y"), a.x[1])?,
                ],
                radius: p.radius,
                v: [
                    ctx.finite(&format!("{f}.vx"), a.v[0])?,
                    ctx.finite(&format!("{f}.vy"), a.v[1])?,
                ],
                omega: 0.0,
            });
        }
        Ok(start)
    }
}

fn listed_grains(ctx: &Ctx, g: &GrainsFile, domain: &Domain, mean_d: f64) -> Result<GrainSet> {
    if g.count.is_some() || g.packing.is_some() {
        return Err(ctx.err(
            "grains.list",
            "give either `count`/`packing` (generated) or [[grains.list]] entries / \
             `grains.data`, not both",
        ));
    }
    let from_data;
    let entries = match &g.data {
        Some(_) if !g.list.is_empty() => {
            return Err(ctx.err(
                "grains.data",
                "give either [[grains.list]] entries or `grains.data`, not both",
            ))
        }
        Some(d) => {
            let file = ctx.file.parent().unwrap_or(Path::new(".")).join(d);
            from_data = crate::reference::datafile::read_grains(&file)
                .map_err(|m| ctx.err("grains.data", format!("{}: {m}", file.display())))?;
            &from_data
        }
        None => &g.list,
    };
    Ok(GrainSet::Listed(listed_entries(
        ctx, entries, domain, mean_d,
    )?))
}

/// Listed grains, each checked: a positive diameter, finite values, the
/// centre in the box.
fn listed_entries(
    ctx: &Ctx,
    entries: &[GrainListFile],
    domain: &Domain,
    mean_d: f64,
) -> Result<Vec<GrainInit>> {
    let lx = domain.lx;
    let mut list = Vec::with_capacity(entries.len());
    for (i, e) in entries.iter().enumerate() {
        let f = format!("grains.list[{i}]");
        let d = ctx.positive(&format!("{f}.diameter"), e.diameter.unwrap_or(mean_d))?;
        let x = ctx.finite(&format!("{f}.x"), e.x)?;
        let y = ctx.finite(&format!("{f}.y"), e.y)?;
        if !(0.0..lx).contains(&x) {
            return Err(ctx.err(format!("{f}.x"), format!("x = {x} is outside [0, {lx})")));
        }
        if !domain.periodic_y && !(domain.ylo..=domain.yhi).contains(&y) {
            return Err(ctx.err(
                format!("{f}.y"),
                format!(
                    "the centre y = {y} is outside the box y ∈ [{}, {}]; move the grain or enlarge box.ly",
                    domain.ylo, domain.yhi
                ),
            ));
        }
        list.push(GrainInit {
            x: [x, y],
            radius: d / 2.0,
            v: [
                ctx.finite(&format!("{f}.vx"), e.vx)?,
                ctx.finite(&format!("{f}.vy"), e.vy)?,
            ],
            omega: ctx.finite(&format!("{f}.omega"), e.omega)?,
        });
    }
    Ok(list)
}

fn generated_grains(
    ctx: &Ctx,
    g: &GrainsFile,
    domain: &Domain,
    mean_d: f64,
    band: [f64; 2],
) -> Result<GrainSet> {
    let width = ctx.non_negative("grains.width", g.width.unwrap_or(0.2))?;
    if width >= 2.0 {
        return Err(ctx.err(
            "grains.width",
            format!("Δr = {width} must be < 2 (diameters d(1 ± Δr/2) must stay positive)"),
        ));
    }
    let region_y = match g.region_y {
        Some([a, b]) => {
            let field = "grains.region_y";
            let (a, b) = (ctx.finite(field, a)?, ctx.finite(field, b)?);
            // in the box, periodic y or not (a band cannot wrap); a
            // reversed band is thinner than a grain (below)
            if a < domain.ylo || b > domain.yhi {
                return Err(ctx.err(
                    field,
                    format!(
                        "[{a}, {b}] leaves the box y ∈ [{}, {}]: give a band inside it",
                        domain.ylo, domain.yhi
                    ),
                ));
            }
            [a, b]
        }
        None => band,
    };
    let d_max = mean_d * (1.0 + width / 2.0);
    if region_y[1] - region_y[0] < d_max {
        return Err(ctx.err(
            "grains.region_y",
            format!(
                "placement band y ∈ [{}, {}] is thinner than one grain (d_max = {d_max}); enlarge box.ly or move the plates",
                region_y[0], region_y[1],
            ),
        ));
    }
    let mean_area = std::f64::consts::PI / 4.0 * mean_d * mean_d * (1.0 + width * width / 12.0);
    let count = match (g.count, g.packing) {
        (Some(_), Some(_)) => {
            return Err(ctx.err("grains.packing", "give `count` or `packing`, not both"))
        }
        (Some(n), None) => n,
        (None, Some(phi)) => {
            let phi = ctx.positive("grains.packing", phi)?;
            (phi * domain.lx * (region_y[1] - region_y[0]) / mean_area).round() as usize
        }
        (None, None) => return Err(ctx.err("grains", "give `count`, `packing` or [[grains.list]]")),
    };
    Ok(GrainSet::Generated {
        count,
        diameter: mean_d,
        width,
        placement: g.placement.unwrap_or(Placement::Lattice),
        region_y,
        velocity: ctx.non_negative("grains.velocity", g.velocity.unwrap_or(0.0))?,
    })
}

/// `output.contact_values`: "single" reproduces the LAMMPS law's output.
fn contact_values(
    ctx: &Ctx,
    v: Option<ContactValues>,
    contact: &ContactParams,
) -> Result<ContactValues> {
    match v.unwrap_or(ContactValues::Applied) {
        ContactValues::Single if contact.model != ContactModel::LammpsHooke => Err(ctx.err(
            "output.contact_values",
            "\"single\" reproduces LAMMPS gran/hooke/history output; it needs the lammps-hooke model",
        )),
        v => Ok(v),
    }
}

/// Refuse a time step above t/10 of the fastest contact time scale (docs/stability.md):
/// the damped normal contact time t_c (or the undamped half-period π/ω0 for
/// an overdamped contact) and the tangential half-period π/sqrt(kt/m_t);
/// and a damping rate × dt above 1.
fn check_timestep(ctx: &Ctx, scene: &Scene, allow: bool) -> Result<()> {
    let report = crate::scene::derived::contact_report(scene);
    if allow {
        return Ok(());
    }
    if let Some(fastest) = report
        .iter()
        .filter(|c| !c.collision.overdamped)
        .min_by(|a, b| {
            a.collision
                .contact_time
                .total_cmp(&b.collision.contact_time)
        })
    {
        let t_c = fastest.collision.contact_time;
        if scene.dt > t_c / 10.0 {
            return Err(ctx.err(
                "dt",
                format!(
                    "dt = {} is above t_c/10 for {} contacts (t_c = {:.4e}, {:.1} steps per contact); \
                     the largest safe dt is {:.4e} (t_c/50 recommended: {:.4e}); \
                     set allow_large_dt = true only if you know why",
                    scene.dt,
                    fastest.kind,
                    t_c,
                    t_c / scene.dt,
                    t_c / 10.0,
                    t_c / 50.0
                ),
            ));
        }
    }
    for c in &report {
        if c.collision.overdamped && scene.dt > c.normal_time / 10.0 {
            return Err(ctx.err(
                "dt",
                format!(
                    "dt = {} is above π/sqrt(kn/meff)/10 = {:.4e} for the overdamped {} contacts \
                     (undamped half-period {:.4e}); lower dt to ≤ {:.4e} (or kn), or set \
                     allow_large_dt = true only if you know why",
                    scene.dt,
                    c.normal_time / 10.0,
                    c.kind,
                    c.normal_time,
                    c.normal_time / 50.0
                ),
            ));
        }
        if scene.dt > c.tangential_time / 10.0 {
            return Err(ctx.err(
                "dt",
                format!(
                    "dt = {} is above t_t/10 for the tangential spring of {} contacts: \
                     t_t = π/sqrt(kt/m_t) = {:.4e} with kt = {:.4e} and contact-point mass \
                     m_t = {:.4e} (faster than the normal contact when kt > kn/3); lower dt to \
                     ≤ {:.4e} or lower contact.kt, or set allow_large_dt = true only if you know why",
                    scene.dt,
                    c.kind,
                    c.tangential_time,
                    c.kt,
                    c.tangential_mass,
                    c.tangential_time / 50.0
                ),
            ));
        }
        if c.damping_rate * scene.dt > 1.0 {
            return Err(ctx.err(
                "dt",
                format!(
                    "damping rate {:.4e} (max of gamma_n and gamma_t·meff/m_t) × dt = {:.3} exceeds 1 \
                     for {} contacts: explicit velocity damping over-corrects within one step and \
                     becomes unstable near 2; lower dt to ≤ {:.4e} or lower gamma_n / gamma_t",
                    c.damping_rate,
                    c.damping_rate * scene.dt,
                    c.kind,
                    0.1 / c.damping_rate
                ),
            ));
        }
    }
    Ok(())
}

/// Largest number of grains (flowing + plate) a scene may declare: ≈ 20 GiB
/// of engine state, the size of the project's machines.
pub const MAX_GRAINS: usize = 50_000_000;

/// Refuse combinations that are undefined or cannot run.
fn check_combinations(ctx: &Ctx, scene: &Scene) -> Result<()> {
    check_grain_limit(ctx, scene)?;
    check_minimum_image(ctx, scene)?;
    check_gravity(ctx, scene)?;
    if let GrainSet::Listed(list) = &scene.grains {
        check_listed_bounds(ctx, scene, list)?;
        check_listed_overlaps(ctx, scene, list)?;
    }
    Ok(())
}

/// Listed grains: the whole disc inside a bounded box, and no deeper in a
/// wall than the run's instability limit (a side with a wall is judged by
/// the wall: grains settled on it overlap it slightly).
fn check_listed_bounds(ctx: &Ctx, scene: &Scene, list: &[GrainInit]) -> Result<()> {
    let d = &scene.domain;
    if d.periodic_y {
        return Ok(());
    }
    let lim = crate::monitor::OVERLAP_LIMIT;
    let (wlo, whi) = scene.walls.map_or((None, None), |w| (w.ylo, w.yhi));
    for (i, e) in list.iter().enumerate() {
        let (y, r) = (e.x[1], e.radius);
        let field = format!("grains.list[{i}]");
        let into = [
            ("walls.ylo", wlo.map(|w| w - (y - r))),
            ("walls.yhi", whi.map(|w| y + r - w)),
        ];
        for (wall, depth) in into {
            if let Some(depth) = depth.filter(|&p| p > lim * r) {
                return Err(ctx.err(
                    &field,
                    format!(
                        "reaches {depth:.4} = {:.2} r into the wall {wall} (y = {y}, radius {r}); \
                         more than {lim} r is refused (a run stops there as unstable); move the grain",
                        depth / r
                    ),
                ));
            }
        }
        let out_lo = wlo.is_none() && y - r < d.ylo;
        let out_hi = whi.is_none() && y + r > d.yhi;
        if out_lo || out_hi {
            return Err(ctx.err(
                format!("{field}.y"),
                format!(
                    "y = {y} with radius {r} leaves the box y ∈ [{}, {}] (a grain must fit \
                     inside it, as generated grains do); move it or enlarge box.ly",
                    d.ylo, d.yhi
                ),
            ));
        }
    }
    Ok(())
}

/// At most [`MAX_GRAINS`] grains, flowing and plate.
fn check_grain_limit(ctx: &Ctx, scene: &Scene) -> Result<()> {
    let n = scene
        .plates
        .iter()
        .fold(scene.grain_count(), |a, p| a.saturating_add(p.count));
    if n > MAX_GRAINS {
        return Err(ctx.err(
            "grains.count",
            format!(
                "{n} grains (flowing + plate) exceed the limit of {MAX_GRAINS} (≈ {:.0} GiB of state); \
                 lower grains.count / packing or enlarge plate spacing",
                crate::scene::derived::memory_estimate_for(n) as f64 / (1u64 << 30) as f64
            ),
        ));
    }
    Ok(())
}

/// Minimum image: a pair must see only one image of its partner.
fn check_minimum_image(ctx: &Ctx, scene: &Scene) -> Result<()> {
    let (_, rmax_free) = scene.radius_range();
    let rmax = scene.plates.iter().map(|p| p.radius).fold(
        if scene.grain_count() > 0 {
            rmax_free
        } else {
            0.0
        },
        f64::max,
    );
    let reach = 2.0 * rmax + scene.skin;
    if rmax > 0.0 && scene.domain.lx <= 2.0 * reach {
        return Err(ctx.err(
            "box.lx",
            format!(
                "lx = {} must exceed 2·(2 r_max + skin) = {:.4} (r_max = {rmax}, skin = {}) so that a \
                 grain meets only one periodic image of another (minimum image); enlarge box.lx \
                 (with plates: a whole multiple of their spacing) or lower neighbor.skin",
                scene.domain.lx,
                2.0 * reach,
                scene.skin
            ),
        ));
    }
    if scene.domain.periodic_y && rmax > 0.0 && scene.domain.ly() <= 2.0 * reach {
        return Err(ctx.err(
            "box.ly",
            format!(
                "ly = {} must exceed 2·(2 r_max + skin) = {:.4} with periodic_y (minimum image); \
                 enlarge box.ly",
                scene.domain.ly(),
                2.0 * reach
            ),
        ));
    }
    Ok(())
}

/// Gravity needs a support: a bounded y with a floor wall or a plate below
/// the grains.
fn check_gravity(ctx: &Ctx, scene: &Scene) -> Result<()> {
    if let Some(g) = scene.gravity.filter(|&g| g > 0.0) {
        if scene.domain.periodic_y && scene.grain_count() > 0 {
            return Err(ctx.err(
                "gravity",
                format!(
                    "gravity g = {g} in a box periodic in y: nothing supports the grains, which \
                     accelerate without bound; remove [gravity] or box.periodic_y"
                ),
            ));
        }
        let floor_wall = scene.walls.is_some_and(|w| w.ylo.is_some());
        let lowest_grain = match &scene.grains {
            GrainSet::Generated { region_y, .. } => region_y[0],
            GrainSet::Listed(l) => l.iter().map(|e| e.x[1]).fold(f64::INFINITY, f64::min),
        };
        let floor_plate = scene.plates.iter().any(|p| p.y < lowest_grain);
        if !scene.domain.periodic_y && scene.grain_count() > 0 && !floor_wall && !floor_plate {
            return Err(ctx.err(
                "gravity",
                "gravity pulls the grains out of the bottom of the box: there is no [walls] ylo \
                 and no plate below them; add walls.ylo or a bottom plate, or remove [gravity]",
            ));
        }
    }
    Ok(())
}

/// Listed grains: no initial overlap beyond the run's instability limit
/// (pairs from the engine's cell list with zero skin: O(n)).
fn check_listed_overlaps(ctx: &Ctx, scene: &Scene, list: &[GrainInit]) -> Result<()> {
    let geo = crate::engine::neighbor::Periodic::new(&scene.domain);
    let lim = crate::monitor::OVERLAP_LIMIT;
    let mut grains = crate::engine::Grains::default();
    for e in list {
        let x = crate::math::vector(e.x[0], e.x[1]);
        grains.push(
            crate::engine::Group::Free,
            x,
            crate::math::Vector::zeros(),
            0.0,
            e.radius,
            1.0,
        );
    }
    // every plate's grains (a row, or where a state puts them) join the
    // pair search
    let mut plate_of = Vec::new();
    for (k, p) in scene.plates.iter().enumerate() {
        for (m, e) in p.start_grains().iter().enumerate() {
            let x = crate::math::vector(e.x[0], e.x[1]);
            let zero = crate::math::Vector::zeros();
            grains.push(
                crate::engine::Group::Plate(k as u16),
                x,
                zero,
                0.0,
                e.radius,
                1.0,
            );
            plate_of.push((k, m));
        }
    }
    let n = list.len();
    let mut pairs = Vec::new();
    crate::engine::neighbor::build_pairs(&grains, &geo, 0.0, &mut pairs);
    // grain–plate overlaps are reported after grain–grain ones, the lowest
    // grain first, then the first plate
    let mut on_plate: Option<(usize, usize, usize, f64)> = None;
    for (i, j) in pairs {
        let (i, j) = (i.min(j) as usize, i.max(j) as usize);
        let (ri, rj) = (grains.radius[i], grains.radius[j]);
        let d = geo.delta(&grains.x[i], &grains.x[j]).norm();
        let overlap = ri + rj - d;
        if i >= n || overlap <= lim * ri.min(rj) {
            continue;
        }
        if j >= n {
            let (k, m) = plate_of[j - n];
            if on_plate.is_none_or(|(i0, k0, m0, _)| (i, k, m) < (i0, k0, m0)) {
                on_plate = Some((i, k, m, overlap));
            }
            continue;
        }
        return Err(ctx.err(
            format!("grains.list[{j}]"),
            format!(
                "overlaps grains.list[{i}] by {overlap:.4} = {:.2} of the smaller radius \
                 (centres {d:.4} apart); more than {lim} r is refused (a run stops \
                 there as unstable); move the grains apart",
                overlap / ri.min(rj)
            ),
        ));
    }
    if let Some((i, k, m, overlap)) = on_plate {
        return Err(ctx.err(
            format!("grains.list[{i}]"),
            format!(
                "overlaps grain {m} of plate {:?} by {overlap:.4} (more than {lim} of the \
                 smaller radius); move the grain or the plate",
                scene.plates[k].name
            ),
        ));
    }
    Ok(())
}
