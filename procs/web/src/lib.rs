//! See it and drive it: the browser view and joystick, live Foxglove telemetry and MCAP
//! recordings of the hexapod (`hexapod proc web`, one process of the supervised set).
//!
//! The web process is an **observer**: it subscribes to the samples the control path
//! publishes anyway (`TeleopCommand`, `FootTargets`, `JointTargets`, `ServoFeedback`,
//! `BusStats`, and in simulation servo-sim's `SimTruth` and `Imu`) and never publishes on it. iceoryx2 publishers never wait for subscribers
//! (safe overflow), so a slow or crashed web process cannot slow the bus; the supervisor
//! restarts it like any other process. The page can drive the robot, but only as a teleop
//! client: each driving page opens its own TCP connection to the teleop server, so the
//! watchdog, the token and the take-over rule stay in teleop.
//!
//! ```text
//!  iceoryx2 samples ──► Observer ──► View ──► state frames ──► /ws ──► page (3D, plots)
//!                          │                                            ▲
//!                          └──► Telemetry ──► foxglove::Context ─┬─► Foxglove WebSocket (:8765)
//!  sim walk's cycles ──► Observer (offline) ───────────────────┘   └─► MCAP file (--record, --out)
//!  supervisor control socket ──► process table ─────────────────────────┘
//!  page joystick ──► /ws ──► teleop TCP client (one per page) ──► teleop server ──► gait ...
//! ```
//!
//! # Parts
//!
//! - [`scene`]: the robot in the world from forward kinematics (legs commanded and
//!   measured, body pose, support polygon); sans-IO.
//! - [`view`]: the page's messages (hello, state frames with plot samples); sans-IO.
//! - [`drive`]: what the page sends and the teleop lines it becomes; sans-IO.
//! - [`truth`]: the simulator's ground truth and IMU as Foxglove messages (`world →
//!   truth/base_link`, contact-force arrows, the true path, `/sim/truth` and `/imu` JSON);
//!   sans-IO. On the real robot nothing publishes them and the rest works as before.
//! - [`observe`]: one sample in, the view and the channels updated; what the live process and
//!   the offline recording both run.
//! - [`telemetry`]: the Foxglove channels (FrameTransforms of every URDF link, SceneUpdate,
//!   JSON channels of every message, Log) and the message builders.
//! - [`record`]: the MCAP file of `--record` (URDF attachment, metadata, names after a
//!   restart).
//! - [`offline`]: the MCAP of `hexapod sim walk --out`: a virtual-time run through the same
//!   observer and channels, simulated time as the clock.
//! - [`procs`]: the process table from the supervisor.
//! - [`limits`]: how many connections are held open, in all and per peer; the
//!   `Sec-WebSocket-Key` check; sans-IO.
//! - [`serve`]: the accept loops of the page server and the Foxglove port under those
//!   limits (header-read and handshake timeouts).
//! - [`server`]: the HTTP routes (the embedded page, `/ws`, `/robot.urdf`) and each page's
//!   teleop connection.
//! - [`process`]: the shell that wires them (iceoryx2, tokio, threads).
//!
//! # The page
//!
//! `assets/` holds the page: plain HTML, CSS and JavaScript written for this project (a
//! small 2D-canvas 3D renderer, plots, joystick), embedded with `include_str!`: no internet,
//! no JavaScript toolchain, nothing to install.

pub mod drive;
pub mod limits;
pub mod observe;
pub mod offline;
pub mod process;
pub mod procs;
pub mod record;
pub mod scene;
pub mod serve;
pub mod server;
pub mod telemetry;
pub mod truth;
pub mod view;
