use std::fmt;
use std::str::FromStr;

use kerrain_gp::AdaptationRule;

/// A prediction method, by the name users type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// Stationary squared-exponential GP.
    Standard,
    DirectInverse,
    BoundedLinear,
    BoundedInverse,
    /// Delaunay linear interpolation.
    Tin,
    Idw,
    Nearest,
    /// The default, the two-scale model (command-line name `adaptive`): a coarse GP trend
    /// blended with TIN through the Bounded-Linear-denoised points, weights and variances
    /// fitted on artificial gaps (module `two_scale`).
    TwoScale,
}

impl Method {
    pub const ALL: [Method; 8] = [
        Method::Standard,
        Method::DirectInverse,
        Method::BoundedLinear,
        Method::BoundedInverse,
        Method::Tin,
        Method::Idw,
        Method::Nearest,
        Method::TwoScale,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::Standard => "standard",
            Method::DirectInverse => "direct-inverse",
            Method::BoundedLinear => "bounded-linear",
            Method::BoundedInverse => "bounded-inverse",
            Method::Tin => "tin",
            Method::Idw => "idw",
            Method::Nearest => "nearest",
            Method::TwoScale => "adaptive",
        }
    }

    /// The paper's adaptation rule, for the adaptive GP methods.
    pub fn adaptation_rule(self) -> Option<AdaptationRule> {
        match self {
            Method::DirectInverse => Some(AdaptationRule::DirectInverse),
            Method::BoundedLinear => Some(AdaptationRule::BoundedLinear),
            Method::BoundedInverse => Some(AdaptationRule::BoundedInverse),
            _ => None,
        }
    }

    /// Whether the method is a GP (and so has a variance).
    pub fn is_gp(self) -> bool {
        matches!(self, Method::Standard | Method::TwoScale) || self.adaptation_rule().is_some()
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!(
                    "unknown method '{s}' (expected one of: {})",
                    names.join(", ")
                )
            })
    }
}
