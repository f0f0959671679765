//! # tempo-adapters
//!
//! Model families, environments and datasets for tempowam.
//!
//! | module | feature | what it holds |
//! |---|---|---|
//! | `dataset` | (always) | LeRobot datasets: a v3.0 writer and a v3.0 / v2.1 reader |
//! | `suite` | `mujoco` | TempoBench: the MuJoCo manipulation suite, its settings and scripted experts, and the privileged planner (`suite::planner`: the expert's plan from the simulator's state, at a controlled strength) |
//! | `suite::camera` | `renderer` | offscreen 64x64 RGB images of TempoBench (headless EGL) |
//! | `monitor` | (always; runtimes by `tempo-backends` features) | the recurrent progress monitor as a `ProgressMonitor` |
//! | `zoo` | (always; runtimes by `tempo-backends` features) | the FastWAM-style and Motus-style model adapters |
//! | `remote` | `remote` | remote WAMs over the openpi websocket protocol: the `RemoteWam` client and a policy server |

pub mod dataset;
pub mod monitor;
#[cfg(feature = "remote")]
pub mod remote;
#[cfg(feature = "mujoco")]
pub mod suite;
pub mod zoo;
