//! A simulated MEMS IMU fixed to the body: the noise-free readings of [`crate::Robot::inertial`]
//! averaged over each output period (the sensor's low-pass filter), plus a constant bias per
//! axis and white noise, all drawn from a seed.

use nalgebra::Vector3;
use rt_config::SimImu;

/// One output sample of the simulated IMU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    /// Simulated time of the sample (the end of its averaging window), s.
    pub time_s: f64,
    /// Specific force in the body frame, m/s².
    pub accel: Vector3<f64>,
    /// Angular velocity in the body frame, rad/s.
    pub gyro: Vector3<f64>,
}

impl ImuReading {
    /// The shared-memory sample (unstamped).
    pub fn to_sample(&self) -> shm_types::Imu {
        shm_types::Imu {
            sample_time_ns: (self.time_s * 1e9).round() as u64,
            accel: [self.accel.x, self.accel.y, self.accel.z],
            gyro: [self.gyro.x, self.gyro.y, self.gyro.z],
            source: shm_types::imu_source::SIMULATED,
            ..Default::default()
        }
    }
}

/// SplitMix64: a small, seedable, well-mixed generator (the noise needs no more).
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// Uniform in [−1, 1).
    fn symmetric(&mut self) -> f64 {
        2.0 * self.unit() - 1.0
    }

    /// Standard normal (Box–Muller, one of the pair).
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.unit(), self.unit());
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }

    fn vector(&mut self, f: impl Fn(&mut Rng) -> f64) -> Vector3<f64> {
        Vector3::new(f(self), f(self), f(self))
    }
}

/// The simulated IMU. Feed it every physics step with [`ImuSim::on_step`]; it gives a reading
/// each output period.
#[derive(Debug, Clone)]
pub struct ImuSim {
    cfg: SimImu,
    rng: Rng,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    period_s: f64,
    next_s: f64,
    sum_accel: Vector3<f64>,
    sum_gyro: Vector3<f64>,
    n: u32,
}

impl ImuSim {
    /// An IMU with `cfg`'s rate, noise and biases (the biases drawn now from its seed).
    pub fn new(cfg: &SimImu) -> Self {
        let mut rng = Rng(cfg.seed ^ 0x1A0_5EED);
        let accel_bias = rng.vector(|r| r.symmetric()) * cfg.accel_bias_mps2;
        let gyro_bias = rng.vector(|r| r.symmetric()) * cfg.gyro_bias_radps;
        let period_s = 1.0 / cfg.rate_hz.max(1.0);
        Self {
            cfg: cfg.clone(),
            rng,
            accel_bias,
            gyro_bias,
            period_s,
            next_s: period_s,
            sum_accel: Vector3::zeros(),
            sum_gyro: Vector3::zeros(),
            n: 0,
        }
    }

    /// The constant biases drawn for this IMU: `(accelerometer m/s², gyroscope rad/s)`.
    pub fn biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.accel_bias, self.gyro_bias)
    }

    /// One physics step ended at `time_s` with the noise-free `accel` and `gyro` (body frame).
    /// Returns a reading when an output period ended.
    pub fn on_step(
        &mut self,
        time_s: f64,
        accel: Vector3<f64>,
        gyro: Vector3<f64>,
    ) -> Option<ImuReading> {
        self.sum_accel += accel;
        self.sum_gyro += gyro;
        self.n += 1;
        if time_s + 1e-9 < self.next_s {
            return None;
        }
        let n = f64::from(self.n.max(1));
        let accel = self.sum_accel / n
            + self.accel_bias
            + self.rng.vector(|r| r.normal()) * self.cfg.accel_noise_mps2;
        let gyro = self.sum_gyro / n
            + self.gyro_bias
            + self.rng.vector(|r| r.normal()) * self.cfg.gyro_noise_radps;
        self.sum_accel = Vector3::zeros();
        self.sum_gyro = Vector3::zeros();
        self.n = 0;
        while self.next_s <= time_s + 1e-9 {
            self.next_s += self.period_s;
        }
        Some(ImuReading {
            time_s,
            accel,
            gyro,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_still_imu_reads_gravity_with_its_bias_and_noise() {
        let cfg = rt_config::Config::default().sim.imu;
        let mut imu = ImuSim::new(&cfg);
        let g = Vector3::new(0.0, 0.0, crate::GRAVITY_MPS2);
        let mut readings = Vec::new();
        for k in 1..=10_000 {
            if let Some(r) = imu.on_step(k as f64 * 1e-3, g, Vector3::zeros()) {
                readings.push(r);
            }
        }
        // 10 s at 200 Hz.
        assert_eq!(readings.len(), 2000);
        let n = readings.len() as f64;
        let mean_a = readings.iter().map(|r| r.accel).sum::<Vector3<f64>>() / n;
        let (ba, bg) = imu.biases();
        assert!((mean_a - g - ba).norm() < 0.01, "{mean_a} {ba}");
        let sd = (readings
            .iter()
            .map(|r| (r.accel.x - mean_a.x).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        assert!(
            (sd - cfg.accel_noise_mps2).abs() < 0.2 * cfg.accel_noise_mps2,
            "{sd}"
        );
        let mean_g = readings.iter().map(|r| r.gyro).sum::<Vector3<f64>>() / n;
        assert!((mean_g - bg).norm() < 1e-4);
        assert!(ba.iter().all(|b| b.abs() <= cfg.accel_bias_mps2));
    }
}
