//! The timing rules of the bus (ARCHITECTURE.md section 7), shared by the scheduler that keeps
//! them and the trace checker that verifies them.

/// Bits on the wire per byte: start bit, 8 data bits, stop bit.
pub const BITS_PER_BYTE: u64 = 10;

/// Time on the wire of a frame of `len` bytes at `baud`, in microseconds, rounded up.
///
/// A frame of n bytes lasts n × 10 / baud seconds; at 1 Mbaud a 12-byte target write is
/// 120 µs. A baud of 0 is treated as 1 (the result is huge, never a division by zero).
pub fn frame_us(len: usize, baud: u32) -> u64 {
    let bits = len as u64 * BITS_PER_BYTE * 1_000_000;
    bits.div_ceil(u64::from(baud.max(1)))
}

/// Busy time of a servo after a sync frame that lists it, µs (the firmware's
/// `FirmwareConfig::busy_sync_us`).
pub const SYNC_BUSY_US: u32 = 100;
/// At most one sync write per this many µs.
pub const SYNC_WRITE_PERIOD_US: u32 = 2200;

/// The per-line and per-servo spacing rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rules {
    /// Minimum idle line between the end of one frame and the start of the next, µs.
    pub inter_frame_gap_us: u32,
    /// Minimum time from the end of a target-position write to a servo until the start of the
    /// next frame to the same servo, µs.
    pub write_busy_us: u32,
    /// Minimum time from the end of any other frame to a servo until the start of the next
    /// frame to the same servo, µs.
    pub other_busy_us: u32,
    /// Minimum time from the end of a sync frame listing a servo until the start of the next
    /// frame to it, µs (protocol version 2: the servo applies its entry in this time).
    pub sync_busy_us: u32,
    /// Minimum time from the start of one sync write to the start of the next, µs (the
    /// servo's control period is 2.14 ms; it takes a new target at its next control step).
    pub sync_write_period_us: u32,
}

impl Rules {
    /// The values of the thesis: 180 µs gap, 5 ms after a target write, 2 ms after others;
    /// and of protocol version 2 (docs/PROTOCOL.md): 100 µs after a sync frame, one sync
    /// write per 2.2 ms.
    pub const THESIS: Rules = Rules {
        inter_frame_gap_us: 180,
        write_busy_us: 5000,
        other_busy_us: 2000,
        sync_busy_us: SYNC_BUSY_US,
        sync_write_period_us: SYNC_WRITE_PERIOD_US,
    };

    /// Busy time of a servo after a frame to it, by whether the frame wrote a target position.
    pub fn busy_us(&self, target_write: bool) -> u64 {
        u64::from(if target_write {
            self.write_busy_us
        } else {
            self.other_busy_us
        })
    }
}

impl Default for Rules {
    fn default() -> Self {
        Rules::THESIS
    }
}

impl From<&rt_config::BusConfig> for Rules {
    fn from(c: &rt_config::BusConfig) -> Self {
        Rules {
            inter_frame_gap_us: c.inter_frame_gap_us,
            write_busy_us: c.write_busy_us,
            other_busy_us: c.other_busy_us,
            sync_busy_us: SYNC_BUSY_US,
            sync_write_period_us: SYNC_WRITE_PERIOD_US,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_durations() {
        assert_eq!(frame_us(12, 1_000_000), 120);
        assert_eq!(frame_us(10, 1_000_000), 100);
        assert_eq!(frame_us(12, 2_000_000), 60);
        // 12 bytes at 115200: 1041.67 µs, rounded up.
        assert_eq!(frame_us(12, 115_200), 1042);
        assert_eq!(frame_us(1, 0), 10_000_000);
    }
}
