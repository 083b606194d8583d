//! Who is served: each connection's activity (`Link`) and the seats of the open connections, with
//! the eviction rule of the module's documentation.

use std::net::IpAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// Modbus connections at once.
pub const MAX_CONNECTIONS: usize = 16;
/// Modbus connections at once from one client address.
pub const PER_CLIENT: usize = 4;
/// A connection without a request for this long is closed.
pub const IDLE: Duration = Duration::from_secs(60);
/// A connection that has not sent a whole request this long after it opened is closed.
pub const FIRST_FRAME: Duration = Duration::from_secs(5);

/// `m` locked; a panic elsewhere while it was held leaves plain data, still usable.
pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// One connection's activity, shared by its service (which records requests), its transport (which
/// closes it at its deadline) and `Clients` (which picks whom to evict).
pub(super) struct Link {
    pub(super) opened: Instant,
    pub(super) last_request: Mutex<Option<Instant>>,
}

impl Link {
    pub(super) fn new() -> Link {
        Link {
            opened: Instant::now(),
            last_request: Mutex::new(None),
        }
    }

    pub(super) fn touch(&self) {
        *lock(&self.last_request) = Some(Instant::now());
    }

    /// When the connection is closed unless a request comes first.
    pub(super) fn deadline(&self) -> Instant {
        match *lock(&self.last_request) {
            None => self.opened + FIRST_FRAME,
            Some(t) => t + IDLE,
        }
    }

    /// The eviction order, least first: connections that never sent a request (the oldest first),
    /// then those that did (the one idle longest first).
    fn rank(&self) -> (bool, Instant) {
        match *lock(&self.last_request) {
            None => (false, self.opened),
            Some(t) => (true, t),
        }
    }
}

/// One open connection: dropping `_close` closes it (its transport sees the channel end).
pub(super) struct Entry {
    pub(super) id: u64,
    pub(super) ip: IpAddr,
    pub(super) link: Arc<Link>,
    pub(super) _close: oneshot::Sender<()>,
}

/// The open connections, and who is evicted for a new one.
#[derive(Default)]
pub(super) struct Clients {
    pub(super) next_id: u64,
    pub(super) open: Vec<Entry>,
}

impl Clients {
    /// Seats a connection from `ip`, first evicting one of `ip`'s when it has `PER_CLIENT`, or one
    /// of all when there are `MAX_CONNECTIONS`: (its id, link, eviction signal).
    pub(super) fn admit(&mut self, ip: IpAddr) -> (u64, Arc<Link>, oneshot::Receiver<()>) {
        if self.open.iter().filter(|e| e.ip == ip).count() >= PER_CLIENT {
            self.evict(|e| e.ip == ip);
        }
        if self.open.len() >= MAX_CONNECTIONS {
            self.evict(|_| true);
        }
        self.next_id += 1;
        let link = Arc::new(Link::new());
        let (close, evicted) = oneshot::channel();
        self.open.push(Entry {
            id: self.next_id,
            ip,
            link: link.clone(),
            _close: close,
        });
        (self.next_id, link, evicted)
    }

    /// Closes the least-ranked connection of those `among` selects.
    fn evict(&mut self, among: impl Fn(&Entry) -> bool) {
        let victim = (self.open.iter().enumerate())
            .filter(|(_, e)| among(e))
            .min_by_key(|(_, e)| e.link.rank())
            .map(|(i, _)| i);
        if let Some(i) = victim {
            self.open.swap_remove(i);
        }
    }
}

/// A connection's place in `Clients`, given up when its service ends.
pub(super) struct Seat {
    pub(super) id: u64,
    pub(super) clients: Arc<Mutex<Clients>>,
}

impl Drop for Seat {
    fn drop(&mut self) {
        lock(&self.clients).open.retain(|e| e.id != self.id);
    }
}
