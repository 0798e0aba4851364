//! Vehicle parameters: Table 1 of the paper plus the rotor, motor and environment figures the
//! paper leaves out. Loaded from TOML and validated ("parse, don't validate").

use serde::{Deserialize, Serialize};

/// The rotor layout of the airframe: where the four rotors sit in the body frame FRD, and so the
/// mixer H that maps squared rotor speeds to thrust and body moments ([`crate::mixer`]).
///
/// Both frames keep the paper's rotor numbering convention for yaw: rotors 1 and 3 spin the same
/// way, 2 and 4 the other, so the yaw row of H is d·(1, −1, 1, −1) in both (eq. 11–12).
/// TOML `vehicle.frame = "plus" | "x"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Frame {
    /// `"plus"`: the paper's H of eq. (12), exactly as printed. Rotors on the body axes at
    /// distance `l` from the centre. Read with the moment r × F of a thrust along −z_b in FRD,
    /// eq. (12) places rotor 1 on the left (0, −l), 2 at the back (−l, 0), 3 on the right
    /// (0, l) and 4 at the front (l, 0); see [`crate::mixer`].
    #[default]
    Plus,
    /// `"x"`: rotors at ±45° to the body axes, arm `l` from the centre: 1 front-right
    /// (s, s), 2 back-right (−s, s), 3 back-left (−s, −s), 4 front-left (s, −s) with
    /// s = l/√2 [m] in FRD; rotors 1 and 3 (one diagonal) spin the same way.
    X,
}

impl Frame {
    /// The TOML / Python name: `"plus"` or `"x"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Plus => "plus",
            Self::X => "x",
        }
    }

    /// Every frame, in the order of their names in [`Frame::NAMES`].
    pub const ALL: [Self; 2] = [Self::Plus, Self::X];

    /// The accepted names, for error messages.
    pub const NAMES: [&'static str; 2] = ["plus", "x"];
}

impl std::fmt::Display for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Reads the names of [`Frame::NAMES`]; any other value (another string, a number, a table) is
/// an error that names the accepted values (the derived enum reader would say "wanted string or
/// table" for a number).
impl<'de> Deserialize<'de> for Frame {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Name;
        impl serde::de::Visitor<'_> for Name {
            type Value = Frame;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("\"plus\" or \"x\"")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Frame, E> {
                v.parse()
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Str(v), &self))
            }
        }
        deserializer.deserialize_str(Name)
    }
}

/// A frame name that is neither `"plus"` nor `"x"`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown frame {given:?}: expected \"plus\" or \"x\"")]
pub struct UnknownFrame {
    /// The name that was given.
    pub given: String,
}

impl std::str::FromStr for Frame {
    type Err = UnknownFrame;

    /// Parses `"plus"` or `"x"` (exactly the TOML names).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|f| f.as_str() == s)
            .ok_or_else(|| UnknownFrame {
                given: s.to_string(),
            })
    }
}

/// Physical parameters of the quadrotor. Defaults are Table 1 (md4-200, MKS units) and, for what
/// Table 1 does not give, documented figures for a vehicle of that class.
///
/// Units: `m` [kg], `l` [m], `jx jy jz` [kg·m²], `b` [N·s²/rad²] (thrust T = bΩ², eq. 11),
/// `d` [N·m·s²/rad²] (rotor drag torque dΩ², eq. 11), `g` [m/s²].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Mass m [kg] (Table 1: 0.8).
    pub m: f64,
    /// Arm length l, rotor to centre of mass [m] (Table 1: 0.27).
    pub l: f64,
    /// Roll inertia J_α [kg·m²] (Table 1: 0.0078).
    pub jx: f64,
    /// Pitch inertia J_β [kg·m²] (Table 1: 0.0080).
    pub jy: f64,
    /// Yaw inertia J_γ [kg·m²] (Table 1: 0.034).
    pub jz: f64,
    /// Thrust factor b [N·s²] (Table 1: 2.88e-7), T_i = bΩ_i².
    pub b: f64,
    /// Drag (yaw torque) factor d [N·m·s²] (Table 1: 8.64e-9).
    pub d: f64,
    /// Gravity g [m/s²] (9.81).
    pub g: f64,
    /// Minimum (idle) rotor speed Ω_min [rad/s]. Default 800 rad/s: idle thrust 4bΩ² ≈ 0.74 N,
    /// 9 % of the hover thrust, enough to keep the props spinning while still letting the
    /// vehicle descend.
    pub rotor_speed_min_rad_s: f64,
    /// Maximum rotor speed Ω_max [rad/s]. Default 3690 rad/s: 4bΩ² ≈ 15.7 N, twice the hover
    /// thrust mg (hover Ω ≈ 2610 rad/s), the usual thrust-to-weight ratio of the md4-200 class.
    pub rotor_speed_max_rad_s: f64,
    /// First-order motor time constant τ [s] (Ω̇ = (Ω_cmd − Ω)/τ); 0 means ideal rotors.
    /// Default 0 (the paper's model); the flight profile uses 0.02 s, typical of small brushless
    /// motors with ESCs.
    pub motor_time_constant_s: f64,
    /// Linear aerodynamic drag coefficients [N·s/m] per inertial axis (F = −c ∘ (v − wind)).
    /// Default 0 (the paper neglects aerodynamics, §2).
    pub linear_drag_n_s_per_m: [f64; 3],
    /// Cheeseman–Bennett ground effect on/off. Default off (the paper's model).
    pub ground_effect: bool,
    /// Rotor radius R [m], used by the ground-effect model. Default 0.12 m (md4-200 props).
    pub rotor_radius_m: f64,
    /// Rotor layout ([`Frame`]): `"plus"` (default, eq. 12 as printed) or `"x"`. Selects the
    /// mixer H ([`crate::mixer::Mixer::new`]).
    pub frame: Frame,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            m: 0.8,
            l: 0.27,
            jx: 0.0078,
            jy: 0.0080,
            jz: 0.034,
            b: 2.88e-7,
            d: 8.64e-9,
            g: 9.81,
            rotor_speed_min_rad_s: 800.0,
            rotor_speed_max_rad_s: 3690.0,
            motor_time_constant_s: 0.0,
            linear_drag_n_s_per_m: [0.0; 3],
            ground_effect: false,
            rotor_radius_m: 0.12,
            frame: Frame::Plus,
        }
    }
}

/// A parameter set that failed to load or validate. The message names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    /// A field is out of its valid range.
    #[error("invalid parameter `{field}` = {value}: {why}")]
    Invalid {
        /// The field name as in TOML.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What is required.
        why: &'static str,
    },
    /// The TOML text did not parse or had unknown/mistyped keys.
    #[error("{0}")]
    Toml(String),
}

impl Params {
    /// Parses and validates parameters from TOML text (missing keys take their defaults,
    /// unknown keys are errors).
    pub fn from_toml_str(text: &str) -> Result<Self, ParamsError> {
        let p: Self = toml::from_str(text).map_err(|e| ParamsError::Toml(e.to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// Serializes to TOML.
    pub fn to_toml_string(&self) -> String {
        // Serializing a plain struct of numbers and bools cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let positive: [(&'static str, f64); 9] = [
            ("m", self.m),
            ("l", self.l),
            ("jx", self.jx),
            ("jy", self.jy),
            ("jz", self.jz),
            ("b", self.b),
            ("d", self.d),
            ("g", self.g),
            ("rotor_radius_m", self.rotor_radius_m),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ParamsError::Invalid {
                    field,
                    value,
                    why: "must be finite and > 0",
                });
            }
        }
        let nonneg: [(&'static str, f64); 6] = [
            ("rotor_speed_min_rad_s", self.rotor_speed_min_rad_s),
            ("rotor_speed_max_rad_s", self.rotor_speed_max_rad_s),
            ("motor_time_constant_s", self.motor_time_constant_s),
            ("linear_drag_n_s_per_m[0]", self.linear_drag_n_s_per_m[0]),
            ("linear_drag_n_s_per_m[1]", self.linear_drag_n_s_per_m[1]),
            ("linear_drag_n_s_per_m[2]", self.linear_drag_n_s_per_m[2]),
        ];
        for (field, value) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ParamsError::Invalid {
                    field,
                    value,
                    why: "must be finite and >= 0",
                });
            }
        }
        if self.rotor_speed_min_rad_s > self.rotor_speed_max_rad_s {
            return Err(ParamsError::Invalid {
                field: "rotor_speed_min_rad_s",
                value: self.rotor_speed_min_rad_s,
                why: "must not exceed rotor_speed_max_rad_s",
            });
        }
        if self.rotor_speed_max_rad_s <= 0.0 {
            return Err(ParamsError::Invalid {
                field: "rotor_speed_max_rad_s",
                value: self.rotor_speed_max_rad_s,
                why: "must be > 0",
            });
        }
        Ok(())
    }

    /// The diagonal inertia tensor J [kg·m²] (body frame).
    pub fn inertia(&self) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(self.jx, self.jy, self.jz)
    }

    /// Total thrust needed to hover, mg [N].
    pub fn hover_thrust(&self) -> f64 {
        self.m * self.g
    }

    /// Rotor speed at hover, √(mg / 4b) [rad/s].
    pub fn hover_rotor_speed(&self) -> f64 {
        (self.hover_thrust() / (4.0 * self.b)).sqrt()
    }

    /// Maximum total thrust 4bΩ_max² [N].
    pub fn max_thrust(&self) -> f64 {
        4.0 * self.b * self.rotor_speed_max_rad_s * self.rotor_speed_max_rad_s
    }

    /// Minimum total thrust 4bΩ_min² [N].
    pub fn min_thrust(&self) -> f64 {
        4.0 * self.b * self.rotor_speed_min_rad_s * self.rotor_speed_min_rad_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_table_1_and_valid() {
        let p = Params::default();
        assert_eq!(
            (p.m, p.l, p.jx, p.jy, p.jz),
            (0.8, 0.27, 0.0078, 0.0080, 0.034)
        );
        assert_eq!((p.b, p.d, p.g), (2.88e-7, 8.64e-9, 9.81));
        p.validate().unwrap();
        // Max thrust ≈ 2× hover, idle well below hover.
        let ratio = p.max_thrust() / p.hover_thrust();
        assert!((1.9..2.1).contains(&ratio), "thrust/weight = {ratio}");
        assert!(p.min_thrust() < 0.15 * p.hover_thrust());
    }

    #[test]
    fn toml_round_trip() {
        let p = Params {
            m: 1.1,
            ground_effect: true,
            ..Params::default()
        };
        let back = Params::from_toml_str(&p.to_toml_string()).unwrap();
        assert_eq!(p, back);
    }

    #[test]
    fn missing_keys_take_defaults() {
        let p = Params::from_toml_str("m = 1.0\n").unwrap();
        assert_eq!(p.m, 1.0);
        assert_eq!(p.l, 0.27);
        assert_eq!(p.frame, Frame::Plus);
    }

    #[test]
    fn frame_names_parse_serialize_and_reject_others() {
        assert_eq!(
            Params::from_toml_str("frame = \"x\"").unwrap().frame,
            Frame::X
        );
        assert_eq!(
            Params::from_toml_str("frame = \"plus\"").unwrap().frame,
            Frame::Plus
        );
        let x = Params {
            frame: Frame::X,
            ..Params::default()
        };
        assert!(x.to_toml_string().contains("frame = \"x\""));
        assert_eq!(Params::from_toml_str(&x.to_toml_string()).unwrap(), x);
        for bad in ["\"X\"", "\"cross\"", "1"] {
            let err = Params::from_toml_str(&format!("frame = {bad}"))
                .unwrap_err()
                .to_string();
            assert!(err.contains("expected \"plus\" or \"x\""), "{bad}: {err}");
        }
        for (name, f) in Frame::NAMES.iter().zip(Frame::ALL) {
            assert_eq!(name.parse::<Frame>().unwrap(), f);
            assert_eq!(f.to_string(), *name);
        }
        let err = "X".parse::<Frame>().unwrap_err().to_string();
        assert!(err.contains("\"plus\" or \"x\""), "{err}");
    }

    #[test]
    fn bad_values_name_the_field() {
        for (text, field) in [
            ("m = -1.0", "`m`"),
            ("m = 0.0", "`m`"),
            ("jy = 0.0", "`jy`"),
            ("b = -2e-7", "`b`"),
            ("d = 0.0", "`d`"),
            ("l = -0.1", "`l`"),
            (
                "rotor_speed_min_rad_s = 4000.0\nrotor_speed_max_rad_s = 3000.0",
                "`rotor_speed_min_rad_s`",
            ),
        ] {
            let err = Params::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains(field), "{text:?} gave {err:?}");
        }
    }

    #[test]
    fn unknown_and_mistyped_keys_are_errors() {
        let err = Params::from_toml_str("mass = 1.0").unwrap_err().to_string();
        assert!(err.contains("mass"), "{err}");
        let err = Params::from_toml_str("m = \"heavy\"")
            .unwrap_err()
            .to_string();
        assert!(err.contains('m'), "{err}");
    }
}
