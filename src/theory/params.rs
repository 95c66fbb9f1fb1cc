//! The theory parameter file: every parameter of the model, the thick layer
//! and the homogeneous ramp, loadable from JSON or TOML; unknown keys are errors.
//!
//! Layout (TOML; JSON has the same nesting, every key optional):
//!
//! ```toml
//! [model]            # ModelParams: rho_star, big_a (A), delta_star, q_exp (a), qx_exp (b),
//!                    #   qy_inner_exp (c), qy_exp (b_prime), mu_f
//! [model.shear_thinning]   # optional: gdot_c, n, mu_inf
//! [layer]            # LayerParams: height, nu_m, g, lx, n, tol, max_newton
//! [ramp]             # RampParams: delta_min, delta_max, rate, dt_max, ...
//! [ramp.fluctuation] # kind = "floor" | "noise", eps, amplitude, seed
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::error::{TheoryError, TheoryResult};
use super::homogeneous::RampParams;
use super::layer::LayerParams;
use super::model::ModelParams;

/// All parameters of the theory module (defaults: the Letter's values, docs/physics.md §4.3).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TheoryParams {
    /// OP model (Letter Eq. FF and Figs. 2–3).
    pub model: ModelParams,
    /// Thick-layer geometry and solver settings.
    pub layer: LayerParams,
    /// Homogeneous quasi-static ramp and fluctuation model.
    pub ramp: RampParams,
}

impl TheoryParams {
    /// Parse from text; `json` selects JSON, otherwise TOML. `path` is only used in messages.
    pub fn from_str_at(text: &str, json: bool, path: &Path) -> TheoryResult<Self> {
        let parsed: Result<Self, String> = if json {
            serde_json::from_str(text).map_err(|e| e.to_string())
        } else {
            toml::from_str(text).map_err(|e| e.to_string())
        };
        let p = parsed.map_err(|message| TheoryError::Parse {
            path: path.to_path_buf(),
            message: message.trim().to_string(),
        })?;
        p.validate()?;
        Ok(p)
    }

    /// Load a params file: `.json` is JSON, anything else TOML.
    pub fn load(path: &Path) -> TheoryResult<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| TheoryError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let json = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        Self::from_str_at(&text, json, path)
    }

    /// Load `path` if given, else the defaults.
    pub fn load_or_default(path: Option<&Path>) -> TheoryResult<Self> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::default()),
        }
    }

    /// Validate every section.
    pub fn validate(&self) -> TheoryResult<()> {
        self.model.validate()?;
        self.layer.validate()?;
        self.ramp.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_and_json_roundtrip_and_unknown_keys() {
        let p = Path::new("/tmp/x.toml");
        let t = TheoryParams::from_str_at(
            "[model]\nA = 30.0\nrho_star = 0.55\n[layer]\nnu_m = 1.0\n",
            false,
            p,
        )
        .unwrap();
        assert_eq!(t.model.big_a, 30.0);
        assert_eq!(t.model.rho_star, 0.55);
        assert_eq!(t.layer.nu_m, 1.0);
        assert_eq!(t.model.delta_star, 0.26);
        let j = serde_json::to_string(&t).unwrap();
        let back = TheoryParams::from_str_at(&j, true, Path::new("p.json")).unwrap();
        assert_eq!(back, t);

        let err = TheoryParams::from_str_at("[model]\nrho_starr = 0.5\n", false, p).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("rho_starr") && msg.contains("/tmp/x.toml"),
            "{msg}"
        );
        let err = TheoryParams::from_str_at(
            r#"{"layer": {"hieght": 3}}"#,
            true,
            Path::new("params.json"),
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("hieght") && msg.contains("params.json"),
            "{msg}"
        );
        let err = TheoryParams::from_str_at("[model]\nrho_star = 2.0\n", false, p).unwrap_err();
        assert!(err.to_string().contains("rho_star"));
    }
}
