//! Quality-of-service settings of every service, as plain numbers.
//!
//! iceoryx2 fixes these when a service is created, and a process that opens an existing
//! service must ask for settings the service satisfies. Every process takes them from here, so
//! whichever process comes first creates the service the others can open. The reasons behind
//! each number are in the crate documentation ("Quality of service").

use crate::names::Topic;

/// Settings of a publish-subscribe service (the iceoryx2 builder setting of the same name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    /// Samples a publisher keeps for subscribers that connect later. `[samples]`
    pub history_size: usize,
    /// Samples queued per subscriber and publisher before the oldest is overwritten. `[samples]`
    pub subscriber_max_buffer_size: usize,
    /// Samples one subscriber may hold at once. `[samples]`
    pub subscriber_max_borrowed_samples: usize,
    /// Publishers that may exist at once. `[ports]`
    pub max_publishers: usize,
    /// Subscribers that may exist at once. `[ports]`
    pub max_subscribers: usize,
    /// Nodes that may have the service open at once. `[nodes]`
    pub max_nodes: usize,
    /// A full subscriber queue drops its oldest sample instead of blocking the publisher.
    pub enable_safe_overflow: bool,
}

/// Settings of an event (wake-up) service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    /// Notifiers that may exist at once. `[ports]`
    pub max_notifiers: usize,
    /// Listeners that may exist at once. `[ports]`
    pub max_listeners: usize,
    /// Nodes that may have the service open at once. `[nodes]`
    pub max_nodes: usize,
    /// Largest event id. `[1]`
    pub event_id_max_value: usize,
}

/// Event id a publisher's notifier sends after publishing a sample.
pub const NEW_SAMPLE_EVENT: usize = 0;

/// The control path: one producer, one consumer, latest value wins.
const CONTROL: PubSubQos = PubSubQos {
    history_size: 1,
    subscriber_max_buffer_size: 4,
    subscriber_max_borrowed_samples: 2,
    max_publishers: 2,
    max_subscribers: 8,
    max_nodes: 16,
    enable_safe_overflow: true,
};

impl Topic {
    /// The publish-subscribe settings of this topic's service.
    pub const fn qos(self) -> PubSubQos {
        match self {
            Topic::TeleopCommand | Topic::FootTargets | Topic::JointTargets => CONTROL,
            Topic::ServoFeedback => CONTROL,
            // The driving gait process and its swap candidate; the candidate drains every
            // millisecond while it stands by, the driver every step.
            Topic::GaitState => CONTROL,
            // Observers (the web view, tests) drain the truth and the IMU a few times a second
            // or every sample; a full queue drops the oldest.
            Topic::SimTruth | Topic::Imu => PubSubQos {
                subscriber_max_buffer_size: 64,
                ..CONTROL
            },
            // Every cycle's statistics must reach a reader that drains a few times a second.
            Topic::BusStats => PubSubQos {
                subscriber_max_buffer_size: 256,
                ..CONTROL
            },
            // One publisher per process, plus overlap while one is swapped or restarted.
            // Subscribers: the supervisor, observers, and a standing-by swap candidate that
            // watches for its predecessor's `Stopping` beat (ik).
            Topic::Heartbeat => PubSubQos {
                subscriber_max_buffer_size: 64,
                max_publishers: 16,
                max_subscribers: 8,
                max_nodes: 24,
                ..CONTROL
            },
            // As many publishers as heartbeats; a reader that drains a few times a second
            // still sees a burst of lines (a full queue drops the oldest), and one that starts
            // late (the web process starts last) gets each process's last start-up lines.
            Topic::Log => PubSubQos {
                history_size: 8,
                subscriber_max_buffer_size: 128,
                max_publishers: 16,
                max_subscribers: 4,
                max_nodes: 24,
                ..CONTROL
            },
        }
    }

    /// The settings of this topic's wake-up event service.
    pub const fn event_qos(self) -> EventQos {
        EventQos {
            max_notifiers: 4,
            max_listeners: 4,
            max_nodes: 16,
            event_id_max_value: 15,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_allows_make_before_break() {
        for topic in Topic::ALL {
            let q = topic.qos();
            assert!(
                q.max_publishers >= 2,
                "{topic}: a new publisher must overlap the old"
            );
            assert!(q.enable_safe_overflow, "{topic}: publishers never block");
            assert!(
                q.history_size >= 1,
                "{topic}: late joiners get the latest sample"
            );
            assert!(
                q.subscriber_max_borrowed_samples >= 2,
                "{topic}: latest-sample drain"
            );
            assert!(q.max_nodes >= q.max_publishers + q.max_subscribers.min(4));
            let e = topic.event_qos();
            assert!(
                e.max_notifiers >= 2 && e.max_listeners >= 2,
                "{topic}: event overlap"
            );
        }
    }

    #[test]
    fn bus_stats_buffer_holds_more_than_two_seconds_of_cycles() {
        // 111 full-update cycles a second at the 9 ms floor.
        assert!(Topic::BusStats.qos().subscriber_max_buffer_size >= 2 * 111);
    }
}
