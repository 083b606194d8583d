//! The service in-process: the HTTP API through the router and on real listeners (`api`), the pick
//! pipeline end to end on rendered scenes (`pipeline`), and the cell network's side, PLC clients over
//! raw TCP and Modbus, cameras and the journal in SQLite and PostgreSQL (`plc`, with issue 33's
//! findings in `plc::hardening`). Every `AppState` turns OpenCV's own threads off for the process
//! (`vision::single_threaded_backend`), as the service does. Ports are ephemeral, scratch
//! directories are named by module and test, and no test changes the environment or the current
//! directory, so the modules share the process. The memory test is a binary of its own
//! (tests/memory.rs): it judges the process's live allocations, which any other test would move.

mod api;
mod pipeline;
mod plc;
mod support;
