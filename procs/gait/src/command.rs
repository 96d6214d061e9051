//! The motion command: what the operator (teleop) asks of the gait.

use core::fmt;

use crate::Gait;

/// Commanded motion, SI units; the fields of the teleop command (ARCHITECTURE.md section 9).
///
/// Velocities are of the body centre in the ground-aligned body frame; height and Euler
/// angles are the body pose of thesis 6.2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionCommand {
    /// Forward speed, m/s.
    pub vx: f64,
    /// Leftward speed, m/s.
    pub vy: f64,
    /// Yaw rate, counter-clockwise seen from above, rad/s.
    pub yaw_rate: f64,
    /// Body height: S0 above the ground, m.
    pub height: f64,
    /// Body yaw Ψ relative to the feet, rad.
    pub yaw: f64,
    /// Body pitch Θ, rad.
    pub pitch: f64,
    /// Body roll Φ, rad.
    pub roll: f64,
    /// Gait to walk with.
    pub gait: Gait,
}

impl MotionCommand {
    /// Standing still, level, at `height` metres, in the tripod gait.
    pub const fn stand(height: f64) -> Self {
        MotionCommand {
            vx: 0.0,
            vy: 0.0,
            yaw_rate: 0.0,
            height,
            yaw: 0.0,
            pitch: 0.0,
            roll: 0.0,
            gait: Gait::Tripod,
        }
    }

    /// Checks that every number is finite and the height is positive. Values beyond the
    /// planner's limits are not errors: the planner saturates them and says so.
    ///
    /// # Errors
    /// The first field that is NaN or infinite, or a height that is not positive.
    pub fn validate(&self) -> Result<(), CommandError> {
        let fields = [
            ("vx", self.vx),
            ("vy", self.vy),
            ("yaw_rate", self.yaw_rate),
            ("height", self.height),
            ("yaw", self.yaw),
            ("pitch", self.pitch),
            ("roll", self.roll),
        ];
        for (field, v) in fields {
            if !v.is_finite() {
                return Err(CommandError::NotFinite { field });
            }
        }
        if self.height <= 0.0 {
            return Err(CommandError::HeightNotPositive);
        }
        Ok(())
    }
}

/// A motion command the planner cannot use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CommandError {
    /// A field is NaN or infinite.
    NotFinite {
        /// The field.
        field: &'static str,
    },
    /// The body height is zero or negative.
    HeightNotPositive,
}

impl fmt::Display for CommandError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CommandError::NotFinite { field } => write!(f, "command field `{field}` is not finite"),
            CommandError::HeightNotPositive => f.write_str("command height must be positive"),
        }
    }
}

impl std::error::Error for CommandError {}
