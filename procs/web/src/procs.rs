//! The process table of the page: the supervisor's status (`hexapod status`), asked over its
//! control socket twice a second, and the changes between two tables as log events.

use std::collections::BTreeMap;
use std::time::Duration;

use hexapod_supervisor::control::{Client, StatusReport};

/// How often the supervisor is asked.
pub const POLL_PERIOD: Duration = Duration::from_millis(500);

/// The process-table message of the page: the status, or why there is none.
pub fn procs_message(status: Result<&StatusReport, &str>) -> String {
    match status {
        Ok(s) => serde_json::json!({ "type": "procs", "status": s }).to_string(),
        Err(e) => serde_json::json!({ "type": "procs", "status": null, "detail": e }).to_string(),
    }
}

/// A change worth a log line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcEvent {
    /// True for failures (a process down, failed, restarted).
    pub warning: bool,
    /// What happened.
    pub text: String,
}

/// Remembers the last table and reports what changed (state, restarts, PID).
#[derive(Debug, Default, Clone)]
pub struct ProcessWatch {
    last: BTreeMap<String, (String, u32, Option<u32>)>,
}

impl ProcessWatch {
    /// The events between the previous table and `status`.
    pub fn update(&mut self, status: &StatusReport) -> Vec<ProcEvent> {
        let mut out = Vec::new();
        for p in &status.processes {
            let now = (p.state.clone(), p.restarts, p.pid);
            match self.last.get(&p.name) {
                None => {}
                Some(before) if *before == now => {}
                Some((state, restarts, pid)) => {
                    let mut text = format!("{}: {} -> {}", p.name, state, p.state);
                    if p.restarts != *restarts {
                        text.push_str(&format!(" (restart {})", p.restarts));
                    }
                    if p.pid != *pid {
                        if let Some(new) = p.pid {
                            text.push_str(&format!(", pid {new}"));
                        }
                    }
                    if let Some(exit) = &p.last_exit {
                        if p.restarts != *restarts {
                            text.push_str(&format!(", last exit: {exit}"));
                        }
                    }
                    let warning =
                        p.restarts != *restarts || !matches!(p.state.as_str(), "ready" | "running");
                    out.push(ProcEvent { warning, text });
                }
            }
            self.last.insert(p.name.clone(), now);
        }
        out
    }
}

/// Asks the supervisor of `instance` for its status, keeping one connection open.
#[derive(Debug)]
pub struct Poller {
    instance: String,
    client: Option<Client>,
}

impl Poller {
    /// A poller for the supervisor of `instance`.
    pub fn new(instance: &str) -> Self {
        Self {
            instance: instance.to_owned(),
            client: None,
        }
    }

    /// The status now.
    ///
    /// # Errors
    /// Why it could not be had (no supervisor, a failed request), as text for the page.
    pub fn poll(&mut self) -> Result<StatusReport, String> {
        if self.client.is_none() {
            let path = hexapod_supervisor::paths::control_socket_path(&self.instance)
                .map_err(|e| e.to_string())?;
            self.client =
                Some(Client::connect(&path, Duration::from_secs(2)).map_err(|e| e.to_string())?);
        }
        let result = self
            .client
            .as_mut()
            .map(|c| c.status().map_err(|e| e.to_string()))
            .unwrap_or_else(|| Err("not connected".into()));
        if result.is_err() {
            self.client = None;
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_supervisor::control::ProcessReport;

    fn report(state: &str, restarts: u32, pid: u32) -> StatusReport {
        StatusReport {
            instance: "t".into(),
            supervisor_pid: 1,
            phase: "up".into(),
            uptime_s: 1.0,
            processes: vec![ProcessReport {
                name: "ik".into(),
                pid: Some(pid),
                state: state.into(),
                restarts,
                uptime_s: None,
                heartbeat_age_ms: None,
                stale: false,
                heartbeat_hz: None,
                reported: None,
                rates: BTreeMap::new(),
                errors: None,
                last_exit: Some("killed by signal 9".into()),
                swap_pid: None,
                program: "hexapod".into(),
                message: None,
            }],
            bus: None,
            motion: None,
            joints: None,
        }
    }

    #[test]
    fn a_restart_is_reported_once_as_a_warning() {
        let mut w = ProcessWatch::default();
        assert!(w.update(&report("running", 0, 10)).is_empty());
        assert!(w.update(&report("running", 0, 10)).is_empty());
        let e = w.update(&report("backoff", 1, 10));
        assert_eq!(e.len(), 1);
        assert!(e[0].warning);
        assert!(
            e[0].text.contains("ik: running -> backoff (restart 1)"),
            "{}",
            e[0].text
        );
        let e = w.update(&report("ready", 1, 11));
        assert_eq!(e[0].text, "ik: backoff -> ready, pid 11");
        assert!(!e[0].warning);
        let msg: serde_json::Value =
            serde_json::from_str(&procs_message(Ok(&report("ready", 1, 11)))).unwrap();
        assert_eq!(msg["status"]["processes"][0]["name"], "ik");
        let msg: serde_json::Value =
            serde_json::from_str(&procs_message(Err("no supervisor"))).unwrap();
        assert!(msg["status"].is_null());
    }
}
