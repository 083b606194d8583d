//! The open connections, so that slow or idle clients cannot lock the others out.
//!
//! At most `max` connections are open, and at most `per_client` from one address. A connection is
//! *busy* while a request of it is being answered and *idle* otherwise (waiting for its first
//! request head, or between keep-alive requests). When a new connection would pass a limit, the
//! connection idle the longest (of that address when the per-client limit is the one reached) is
//! closed to make room — an idle HTTP connection may be closed at any time, and a client trickling
//! its request head is idle until the head is complete. Only when every connection in the way is
//! busy is the new one refused (closed at once). So hundreds of sockets that never finish their
//! headers, reopened as they are closed, cost a legitimate client at most a reconnect: its own
//! connection leaves the idle state within a round trip of connecting.

use std::net::IpAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::Notify;

/// One connection's entry: its address, since when it is idle (None: busy), and its close signal.
struct Entry {
    id: u64,
    ip: IpAddr,
    idle_since: Option<Instant>,
    close: Arc<Notify>,
}

/// The registry of open connections.
pub(super) struct Conns {
    max: usize,
    per_client: usize,
    open: Mutex<Vec<Entry>>,
    next: AtomicU64,
    /// Connections closed to make room (for the metrics and tests).
    pub evicted: AtomicU64,
    /// Connections refused because every one in the way was busy.
    pub refused: AtomicU64,
}

/// A connection's handle: marks it busy or idle, and removes it when dropped.
pub(super) struct Handle {
    conns: Arc<Conns>,
    id: u64,
    /// Notified when the connection is to be closed.
    pub close: Arc<Notify>,
}

impl Conns {
    pub(super) fn new(max: usize, per_client: usize) -> Arc<Conns> {
        Arc::new(Conns {
            max: max.max(1),
            per_client: per_client.clamp(1, max.max(1)),
            open: Mutex::new(Vec::new()),
            next: AtomicU64::new(1),
            evicted: AtomicU64::new(0),
            refused: AtomicU64::new(0),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Entry>> {
        self.open.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Admits a connection from `ip` (closing the longest-idle one in the way if needed), or None
    /// when every connection in the way is busy.
    pub(super) fn admit(self: &Arc<Self>, ip: IpAddr) -> Option<Handle> {
        let mut open = self.lock();
        let of_client = open.iter().filter(|e| e.ip == ip).count();
        let in_way: Option<IpAddr> = if of_client >= self.per_client {
            Some(ip)
        } else if open.len() >= self.max {
            None
        } else {
            return Some(self.insert(&mut open, ip));
        };
        let victim = open
            .iter()
            .enumerate()
            .filter(|(_, e)| in_way.is_none_or(|a| e.ip == a))
            .filter_map(|(k, e)| e.idle_since.map(|t| (t, e.id, k)))
            .min()
            .map(|(_, _, k)| k);
        let Some(k) = victim else {
            self.refused.fetch_add(1, Ordering::Relaxed);
            return None;
        };
        open.swap_remove(k).close.notify_one();
        self.evicted.fetch_add(1, Ordering::Relaxed);
        Some(self.insert(&mut open, ip))
    }

    fn insert(self: &Arc<Self>, open: &mut Vec<Entry>, ip: IpAddr) -> Handle {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let close = Arc::new(Notify::new());
        open.push(Entry {
            id,
            ip,
            idle_since: Some(Instant::now()),
            close: close.clone(),
        });
        Handle {
            conns: self.clone(),
            id,
            close,
        }
    }

    /// Open connections now.
    pub(super) fn len(&self) -> usize {
        self.lock().len()
    }

    fn set_idle(&self, id: u64, idle: bool) {
        if let Some(e) = self.lock().iter_mut().find(|e| e.id == id) {
            e.idle_since = idle.then(Instant::now);
        }
    }
}

impl Handle {
    /// A request of this connection is being answered (`true`) or was answered (`false`).
    pub(super) fn busy(&self, busy: bool) {
        self.conns.set_idle(self.id, !busy);
    }
}

impl Drop for Handle {
    fn drop(&mut self) {
        self.conns.lock().retain(|e| e.id != self.id);
    }
}

/// Marks its connection busy while it lives: made when a request comes, carried by the answer's
/// body, and dropped — the connection idle again — when the body has been sent (or dropped).
pub(super) struct Busy(Arc<Handle>);

impl Busy {
    pub(super) fn new(h: Arc<Handle>) -> Busy {
        h.busy(true);
        Busy(h)
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        self.0.busy(false);
    }
}

/// An answer's body that keeps its connection [`Busy`] until it is sent.
pub(super) struct Sending {
    pub inner: axum::body::Body,
    pub _busy: Busy,
}

impl http_body::Body for Sending {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        std::pin::Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}
