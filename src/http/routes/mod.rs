//! Route groups. Each group names its routes once, in a `routes!` block that builds both its
//! `Router` and its `ROUTES` list (method, path), so the list `openapi.yaml` is tested against is
//! the routing itself.

/// `routes! { get "/path" => handler, … }` → `pub const ROUTES` and `pub fn router()`.
macro_rules! routes {
    ($( $method:ident $path:literal => $handler:path ),+ $(,)?) => {
        /// (method, path) of every route of this group.
        pub const ROUTES: &[(&str, &str)] = &[$((stringify!($method), $path)),+];

        /// The group's router.
        pub fn router() -> axum::Router<crate::http::AppState> {
            axum::Router::new()$(.route($path, axum::routing::$method($handler)))+
        }
    };
}

pub mod calibrate;
pub mod cameras;
pub mod cell;
pub mod console;
pub mod info;
pub mod journal;
pub mod motion;
pub mod plc;
pub mod vision;

mod headers;
