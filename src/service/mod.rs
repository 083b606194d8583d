//! The running service, independent of protocol: the cell in effect, the camera sources, the worker
//! pool, the metrics, the PLC pick flow and its answer store, the recorder and the journal writer.
//! The protocols (`http`, `modbus`) are leaves on top: each turns its wire into calls here.

mod metrics;
pub mod pick;
pub mod plc;
mod plc_store;
mod pool;
mod record;
mod settings;
mod state;

pub use settings::Settings;
pub use state::Service;
