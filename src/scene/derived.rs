//! Numbers derived from a scene before it runs: contact times and
//! restitution of every contact kind, steps per contact, memory estimate.

use super::{Collision, ContactParams, Scene};

/// The analytic collision of one kind of contact.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ContactKind {
    /// `"grain–grain"`, `"grain–plate <name>"`, `"grain–wall"`, `"plate–plate"`.
    pub kind: String,
    /// Effective mass used (lightest case: shortest contact time).
    pub meff: f64,
    /// Contact time and restitution.
    pub collision: Collision,
    /// t_c / dt.
    pub steps_per_contact: f64,
    /// Undamped normal half-period π / sqrt(kn/meff) (the stability scale
    /// also when the contact is overdamped).
    pub normal_time: f64,
    /// Tangential effective mass m_t of the contact point: 1/m_t = Σ over
    /// the two bodies of (1 + 1/κ)/m for a rotating disc, 1/m for a plate
    /// grain (plates do not rotate); m_t = meff κ/(1+κ) for two free grains.
    pub tangential_mass: f64,
    /// Tangential half-period π / sqrt(kt/m_t) (infinite when kt = 0 or μ = 0).
    pub tangential_time: f64,
    /// Largest damping rate on a relative velocity: max(γn, γt meff/m_t).
    pub damping_rate: f64,
    /// Tangential stiffness kt of this kind's contact law.
    pub kt: f64,
}

impl ContactKind {
    /// The shortest time scale of the contact: the damped t_c, or the
    /// undamped normal half-period when overdamped, or the tangential one.
    pub fn fastest_time(&self) -> f64 {
        let normal = if self.collision.overdamped {
            self.normal_time
        } else {
            self.collision.contact_time
        };
        normal.min(self.tangential_time)
    }
}

/// Every contact kind the scene can produce, for its lightest (fastest) case.
pub fn contact_report(scene: &Scene) -> Vec<ContactKind> {
    use crate::math::INERTIA_FACTOR as KAPPA;
    let mut out = Vec::new();
    let n = scene.grain_count();
    let (rmin, _) = scene.radius_range();
    // inverse tangential mass of one body: a free disc, or a plate grain
    let inv_disc = |m: f64| (1.0 + 1.0 / KAPPA) / m;
    let mut push = |kind: String, mi: f64, mj: Option<f64>, inv_t: f64, p: &ContactParams| {
        let meff = match mj {
            Some(mj) => mi * mj / (mi + mj),
            None => mi,
        };
        let collision = p.collision(meff);
        let m_t = 1.0 / inv_t;
        let tangential_time = if p.kt > 0.0 && p.mu > 0.0 {
            std::f64::consts::PI / (p.kt / m_t).sqrt()
        } else {
            f64::INFINITY
        };
        let damping_rate = p.gamma_n.max(if p.mu > 0.0 {
            p.gamma_t * meff / m_t
        } else {
            0.0
        });
        out.push(ContactKind {
            kind,
            meff,
            collision,
            steps_per_contact: collision.contact_time / scene.dt,
            normal_time: std::f64::consts::PI / (p.kn / meff).sqrt(),
            tangential_mass: m_t,
            tangential_time,
            damping_rate,
            kt: p.kt,
        });
    };
    if n > 0 {
        let m = scene.grain_mass(rmin);
        if n >= 2 {
            push(
                "grain–grain".into(),
                m,
                Some(m),
                2.0 * inv_disc(m),
                &scene.contact,
            );
        }
        for p in &scene.plates {
            let mp = p.grain_mass;
            push(
                format!("grain–plate {}", p.name),
                m,
                Some(mp),
                inv_disc(m) + 1.0 / mp,
                &scene.contact,
            );
        }
        if let Some(w) = &scene.walls {
            push("grain–wall".into(), m, None, inv_disc(m), &w.contact);
        }
    }
    for (a, pa) in scene.plates.iter().enumerate() {
        for pb in &scene.plates[a + 1..] {
            push(
                format!("plate {} – plate {}", pa.name, pb.name),
                pa.grain_mass,
                Some(pb.grain_mass),
                1.0 / pa.grain_mass + 1.0 / pb.grain_mass,
                &scene.contact,
            );
        }
    }
    out
}

/// Fewer steps than this per fastest contact time draws a warning.
pub const WARN_STEPS_PER_CONTACT: f64 = 50.0;

/// A damping rate times dt above this draws a warning.
pub const WARN_DAMPING_DT: f64 = 0.1;

/// Warnings about the time step (printed by `granflow run` on stderr and by
/// `granflow check`): dt above t/50 of the damped normal contact time, of the
/// undamped normal half-period of an overdamped contact, or of the
/// tangential half-period; damping rate × dt above 0.1.
pub fn timestep_warnings(scene: &Scene) -> Vec<String> {
    let dt = scene.dt;
    let mut w = Vec::new();
    for c in contact_report(scene) {
        let (name, t) = if c.collision.overdamped {
            (
                "undamped normal half-period π/sqrt(kn/meff) (overdamped contact)",
                c.normal_time,
            )
        } else {
            ("contact time t_c", c.collision.contact_time)
        };
        if dt > t / WARN_STEPS_PER_CONTACT {
            w.push(format!(
                "{}: dt = {dt:e} is {:.1} steps per {name} {t:.4e} (e = {:.4}); fewer than {WARN_STEPS_PER_CONTACT} steps make the restitution and contact forces inaccurate; dt ≤ {:.4e} recommended",
 c.kind,
 t / dt,
 c.collision.restitution,
 t / WARN_STEPS_PER_CONTACT
            ));
        }
        if dt > c.tangential_time / WARN_STEPS_PER_CONTACT {
            w.push(format!(
                "{}: dt = {dt:e} is {:.1} steps per tangential half-period π/sqrt(kt/m_t) = {:.4e} (m_t = {:.4e}); the tangential spring is {} the normal one (kt > kn κ/(1+κ) = kn/3 makes it faster); dt ≤ {:.4e} recommended, or lower kt",
 c.kind,
 c.tangential_time / dt,
 c.tangential_time,
 c.tangential_mass,
 if c.tangential_time < c.normal_time { "faster than" } else { "slower than" },
 c.tangential_time / WARN_STEPS_PER_CONTACT
            ));
        }
        if c.damping_rate * dt > WARN_DAMPING_DT {
            w.push(format!(
                "{}: damping rate {:.4e} × dt = {:.3} (> {WARN_DAMPING_DT}); explicit velocity damping loses accuracy and is refused above 1; lower dt or gamma_n/gamma_t",
 c.kind,
 c.damping_rate,
 c.damping_rate * dt
            ));
        }
    }
    w
}

/// Rough upper bound of the engine's memory in bytes: per-grain state plus
/// ~3 neighbour pairs per grain with their history (2D dense packing).
pub fn memory_estimate(scene: &Scene) -> usize {
    memory_estimate_for(scene.total_grains())
}

/// [`memory_estimate`] for `n` grains in total (saturating).
pub fn memory_estimate_for(n: usize) -> usize {
    let per_grain = 8 * (2 * 4 + 6) + 16; // x, v, f, x_at_build (2D), omega, torque, r, m, 1/m, 1/I, ids
    let per_pair = 8 * 8; // indices, shear (2), start step, outputs
    n.saturating_mul(per_grain + 4 * per_pair)
}

/// Bytes this process may still allocate, from what the machine says: the
/// kernel's `MemAvailable` (/proc/meminfo), the cgroup's limit less its use
/// (v2 `memory.max`, v1 `memory.limit_in_bytes`) and the address-space limit
/// (`ulimit -v`) less the process' virtual size; the smallest of them. None
/// where none can be read (not Linux).
pub fn available_memory() -> Option<u64> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let num = |s: &str| s.trim().parse::<u64>().ok();
    let field_kib = |text: &str, key: &str| {
        text.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(num)
            .map(|k| k.saturating_mul(1024))
    };
    let mut limits = Vec::new();
    if let Some(t) = read("/proc/meminfo") {
        limits.extend(field_kib(&t, "MemAvailable:"));
    }
    for (max, used) in [
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ] {
        if let (Some(m), Some(u)) = (
            read(max).as_deref().and_then(num),
            read(used).as_deref().and_then(num),
        ) {
            limits.push(m.saturating_sub(u));
        }
    }
    let address_limit = read("/proc/self/limits").and_then(|t| {
        t.lines()
            .find(|l| l.starts_with("Max address space"))
            .and_then(|l| l.split_whitespace().nth(3))
            .and_then(num)
    });
    if let Some(limit) = address_limit {
        let size = read("/proc/self/status").and_then(|t| field_kib(&t, "VmSize:"));
        limits.push(limit.saturating_sub(size.unwrap_or(0)));
    }
    limits.into_iter().min()
}

/// Refuse a scene whose engine state ([`memory_estimate`]) exceeds the
/// memory this process may still allocate ([`available_memory`]): the
/// allocation would abort the process, or swap.
pub fn check_memory(scene: &Scene) -> crate::error::Result<()> {
    let need = memory_estimate(scene) as u64;
    let Some(have) = available_memory() else {
        return Ok(());
    };
    if need <= have {
        return Ok(());
    }
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    Err(crate::error::Error::SceneInvalid {
        file: scene.source.clone(),
        field: "grains.count".into(),
        message: format!(
            "{} grains (flowing + plate) need ≈ {:.0} MiB of engine state, more than the {:.0} MiB \
             this process may allocate (the least of MemAvailable, the cgroup's memory limit and \
             ulimit -v); lower grains.count / packing, or run where more memory is free",
            scene.total_grains(),
            mib(need),
            mib(have)
        ),
    })
}
