//! # tempo-adapters
//!
//! Model families, environments and datasets for tempowam.
//!
//! | feature | module | what it adds |
//! |---|---|---|
//! | `mujoco` | [`suite`] | TempoBench: the MuJoCo manipulation suite, its settings and scripted experts |
//! | `renderer` | | offscreen 64x64 RGB observations of TempoBench |
//! | `remote` | | remote WAMs over the openpi websocket protocol |

pub mod dataset;
#[cfg(feature = "mujoco")]
pub mod suite;
