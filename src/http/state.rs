//! The HTTP server's state: the running [`Service`] and what only HTTP needs (the body budget, the
//! wrong-key limiter, the connection registry, request ids). Layers and extractors take only
//! the part they use, through axum's `FromRef`.

use crate::api::Error as ApiError;
use crate::config::Cell;
use crate::service::{Service, Settings};
use axum::extract::FromRef;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

struct Inner {
    service: Service,
    inflight: Arc<super::inflight::InflightBytes>,
    /// Wrong keys by client address, and the token they are checked against.
    keys: super::auth::Keys,
    next_id: AtomicU64,
    /// The HTTP server's connection registry, once `serve` runs (for the metrics).
    conns: std::sync::OnceLock<Arc<super::conns::Conns>>,
}

/// The state every handler receives: the service (`Deref`) and the HTTP server's own parts.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

impl std::ops::Deref for AppState {
    type Target = Service;
    fn deref(&self) -> &Service {
        &self.0.service
    }
}

impl FromRef<AppState> for Service {
    fn from_ref(st: &AppState) -> Service {
        st.0.service.clone()
    }
}

impl FromRef<AppState> for Arc<super::inflight::InflightBytes> {
    fn from_ref(st: &AppState) -> Self {
        st.0.inflight.clone()
    }
}

impl FromRef<AppState> for super::auth::Keys {
    fn from_ref(st: &AppState) -> Self {
        st.0.keys.clone()
    }
}

impl AppState {
    /// Starts the service (`Service::new`) and the HTTP server's parts.
    pub fn new(cell: Cell, settings: Settings) -> Result<Self, ApiError> {
        let inflight = Arc::new(super::inflight::InflightBytes::new(
            settings.max_inflight_body_bytes,
            settings.body_limit_bytes,
        ));
        let keys = super::auth::Keys::new(settings.token.clone());
        Ok(Self::of(Service::new(cell, settings)?, inflight, keys))
    }

    fn of(service: Service, inflight: Arc<super::inflight::InflightBytes>, keys: super::auth::Keys) -> Self {
        AppState(Arc::new(Inner {
            service,
            inflight,
            keys,
            next_id: AtomicU64::new(1),
            conns: std::sync::OnceLock::new(),
        }))
    }

    /// The running service (for the protocols beside HTTP, e.g. Modbus).
    pub fn service(&self) -> &Service {
        &self.0.service
    }

    pub(super) fn next_id(&self) -> &AtomicU64 {
        &self.0.next_id
    }

    pub(super) fn keys(&self) -> &super::auth::Keys {
        &self.0.keys
    }

    pub(super) fn set_conns(&self, c: Arc<super::conns::Conns>) {
        let _ = self.0.conns.set(c);
    }

    /// The connection registry, when the HTTP server runs.
    pub(super) fn conns(&self) -> Option<&Arc<super::conns::Conns>> {
        self.0.conns.get()
    }

    pub(super) fn inflight(&self) -> Arc<super::inflight::InflightBytes> {
        self.0.inflight.clone()
    }
}
