//! The seven-point calibration of thesis 2.4.4, guided, over the line.
//!
//! ```text
//!  for each reference angle r_k = 45°, 90°, …, 315°:
//!      move there (the servo's present calibration), wait until it stands still,
//!      read the raw potentiometer sample a_k (register 23),
//!      ask the true angle θ_k (the operator's protractor, or the simulator's truth)
//!  fit servo-fw's not-a-knot spline through (θ_k, a_k)          Calibration::new
//!  re-sample it at the reference angles: c_j = s(r_j)             Calibration::reference_adc
//!  write c_j to registers 15..=21, read them back, commit (register 22 = 1): the servo
//!      builds the same spline through (r_j, c_j) and keeps it in its EEPROM
//!  verify at other angles: reported angle (register 3) against the true angle there
//! ```
//!
//! The measured angles θ_k fall where the servo stopped, near but not at the references, so
//! the spline through them is re-sampled at the fixed reference angles: the firmware stores
//! seven ADC values only (the angles are the constants `REFERENCE_DEG`). The re-sampling error
//! is that of a spline through seven points of a smooth spline, far below the 0.2° goal.

use std::time::{Duration, Instant};

use servo_fw::calibration::{CalibrationPoint, CALIBRATION_POINTS, REFERENCE_DEG};
use servo_fw::registers::{Register, RegisterValue};
use servo_fw::Calibration;

use crate::link::ServoLink;
use crate::ops::{self, Reading, ToolError};
use crate::regs;

/// Where the servo stands, as it reports it and as its potentiometer reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Standing {
    /// The angle the servo was sent to, degrees.
    pub commanded_deg: f64,
    /// Present position (register 3), degrees: what its calibration makes of `adc`.
    pub reported_deg: f64,
    /// The raw potentiometer sample (register 23), counts.
    pub adc: u16,
}

/// One point of the procedure: where it stood and the true angle there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// Where the servo stood.
    pub at: Standing,
    /// The true angle, degrees.
    pub true_deg: f64,
}

impl Measured {
    /// Reported minus true angle, degrees.
    pub fn error_deg(&self) -> f64 {
        self.at.reported_deg - self.true_deg
    }
}

/// What a calibration did.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationReport {
    /// The seven points, with the errors of the old calibration.
    pub points: Vec<Measured>,
    /// The ADC values written to registers 15..=21.
    pub stored_adc: [f32; CALIBRATION_POINTS],
    /// The check at other angles, with the new calibration.
    pub verified: Vec<Measured>,
}

impl CalibrationReport {
    /// Largest error of the old calibration at the references, degrees.
    pub fn max_error_before_deg(&self) -> f64 {
        self.points
            .iter()
            .map(|m| m.error_deg().abs())
            .fold(0.0, f64::max)
    }

    /// Largest error of the new calibration at the verification angles, degrees.
    pub fn max_error_after_deg(&self) -> f64 {
        self.verified
            .iter()
            .map(|m| m.error_deg().abs())
            .fold(0.0, f64::max)
    }
}

/// Angles to verify a calibration at by default: halfway between the references.
pub const VERIFY_DEG: [f64; 6] = [67.5, 112.5, 157.5, 202.5, 247.5, 292.5];

/// Moves servo `id` to `deg` and waits until it stands still (two potentiometer samples
/// `settle` apart agree, at most 5 s), then reads where it stands.
///
/// # Errors
/// As [`ops::read`] and [`ops::start_move`].
pub fn stand_at(
    link: &mut ServoLink,
    id: u8,
    deg: f64,
    settle: Duration,
) -> Result<Standing, ToolError> {
    ops::start_move(link, id, deg, None)?;
    let start = Instant::now();
    let mut last = None;
    let adc = loop {
        std::thread::sleep(settle);
        let adc = match ops::read(link, id, Register::PositionAdc)?.value {
            RegisterValue::PositionAdc(a) => a,
            _ => 0,
        };
        if last == Some(adc) || start.elapsed() > Duration::from_secs(5) {
            break adc;
        }
        last = Some(adc);
    };
    let reported_deg = match ops::read(link, id, Register::PresentPosition)?.value {
        RegisterValue::PresentPosition(c) => regs::counts_to_deg(c),
        _ => f64::NAN,
    };
    Ok(Standing {
        commanded_deg: deg,
        reported_deg,
        adc,
    })
}

/// Runs the procedure on servo `id`: `truth` gives the true angle where the servo stands
/// (the operator's measurement, or the simulator's model); `verify_deg` are the angles to
/// check the result at.
///
/// # Errors
/// [`ToolError::Refused`] when the points do not make a monotonic calibration (a wrong
/// measurement, most likely) or the servo refuses the commit; the line's errors.
pub fn calibrate(
    link: &mut ServoLink,
    id: u8,
    truth: &mut dyn FnMut(&Standing) -> Result<f64, ToolError>,
    verify_deg: &[f64],
    settle: Duration,
) -> Result<CalibrationReport, ToolError> {
    ops::read(link, id, Register::Id)?;
    let mut points = Vec::with_capacity(CALIBRATION_POINTS);
    for r in REFERENCE_DEG {
        let at = stand_at(link, id, r, settle)?;
        let true_deg = truth(&at)?;
        points.push(Measured { at, true_deg });
    }
    let fit = fit(&points)?;
    let stored_adc = fit.reference_adc().map(|v| v as f32);
    for (k, adc) in stored_adc.iter().enumerate() {
        ops::write_verified(
            link,
            id,
            RegisterValue::Calibration {
                point: k as u8,
                adc: *adc,
            },
        )?;
    }
    ops::write(link, id, RegisterValue::CalCommit(1))?;
    // After a commit the staged points equal the ones in use: register 22 reads 0.
    match ops::read(link, id, Register::CalCommit)? {
        Reading {
            value: RegisterValue::CalCommit(0),
            ..
        } => {}
        _ => {
            return Err(ToolError::Refused(format!(
                "servo {id} did not take the calibration (register 22 still reads 1: the \
                 points are not monotonic for it)"
            )))
        }
    }
    let mut verified = Vec::with_capacity(verify_deg.len());
    for &d in verify_deg {
        let at = stand_at(link, id, d, settle)?;
        let true_deg = truth(&at)?;
        verified.push(Measured { at, true_deg });
    }
    Ok(CalibrationReport {
        points,
        stored_adc,
        verified,
    })
}

/// The calibration through the measured points (servo-fw's not-a-knot spline).
///
/// # Errors
/// [`ToolError::Refused`] when the points do not make a monotonic spline (or repeat an
/// angle): a wrong measurement.
pub fn fit(points: &[Measured]) -> Result<Calibration, ToolError> {
    let pts: [CalibrationPoint; CALIBRATION_POINTS] = core::array::from_fn(|k| {
        points.get(k).map_or(
            CalibrationPoint {
                angle_rad: f64::NAN,
                adc: f64::NAN,
            },
            |m| CalibrationPoint {
                angle_rad: m.true_deg.to_radians(),
                adc: f64::from(m.at.adc),
            },
        )
    });
    Calibration::new(pts).map_err(|e| {
        ToolError::Refused(format!(
            "the measured angles do not make a calibration ({e}): check the measurements"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measured(true_deg: f64, adc: u16) -> Measured {
        Measured {
            at: Standing {
                commanded_deg: true_deg,
                reported_deg: true_deg,
                adc,
            },
            true_deg,
        }
    }

    #[test]
    fn the_fit_goes_through_the_points_and_refuses_nonsense() {
        let counts_per_deg = 4095.0 / 300.0;
        let pts: Vec<Measured> = REFERENCE_DEG
            .iter()
            .map(|d| measured(d + 1.0, ((d - 30.0) * counts_per_deg).round() as u16))
            .collect();
        let c = fit(&pts).unwrap();
        for m in &pts {
            let a = c.angle_to_adc(m.true_deg.to_radians());
            assert!((a - f64::from(m.at.adc)).abs() < 1e-6);
        }
        let mut bad = pts.clone();
        bad[3].true_deg = bad[2].true_deg;
        assert!(fit(&bad).unwrap_err().to_string().contains("measurements"));
    }
}
