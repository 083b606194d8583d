//! The byte budget of request bodies in flight (`serve --max-inflight-body-mib`), shared by all
//! requests, with each client address's part and the part of unauthenticated requests
//! (see `body` for how bodies take from it).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// The shared byte budget of bodies in flight, the part of it unauthenticated requests hold, and
/// each client address's part.
#[derive(Debug)]
pub(super) struct InflightBytes {
    limit: usize,
    /// One client address's part at most.
    per_client: usize,
    used: AtomicUsize,
    open_used: AtomicUsize,
    by_client: std::sync::Mutex<std::collections::HashMap<std::net::IpAddr, usize>>,
}

/// Adds `n` to `counter` unless that passes `limit`.
fn add_within(counter: &AtomicUsize, n: usize, limit: usize) -> bool {
    counter
        .fetch_update(Ordering::AcqRel, Ordering::Acquire, |u| {
            u.checked_add(n).filter(|&t| t <= limit)
        })
        .is_ok()
}

impl InflightBytes {
    /// `limit` in all; a client address half of it, but never less than one body at the
    /// per-request limit `body_limit`.
    pub(super) fn new(limit: usize, body_limit: usize) -> Self {
        InflightBytes {
            limit,
            per_client: (limit / 2).max(body_limit),
            used: AtomicUsize::new(0),
            open_used: AtomicUsize::new(0),
            by_client: Default::default(),
        }
    }

    /// Adds `n` (or, with `give`, gives it back) to `client`'s part, within its share.
    fn client_add(&self, client: Option<std::net::IpAddr>, n: usize, give: bool) -> bool {
        let Some(ip) = client else { return true };
        let mut m = self.by_client.lock().unwrap_or_else(|p| p.into_inner());
        let cur = m.get(&ip).copied().unwrap_or(0);
        let next = if give {
            cur.saturating_sub(n)
        } else {
            match cur.checked_add(n).filter(|&t| t <= self.per_client) {
                Some(t) => t,
                None => return false,
            }
        };
        if next == 0 {
            m.remove(&ip);
        } else {
            m.insert(ip, next);
        }
        true
    }

    /// Bytes held by requests in progress.
    pub(super) fn used(&self) -> usize {
        self.used.load(Ordering::Relaxed)
    }

    /// Takes `n` bytes: within the budget, within half of it for one client address, and for an
    /// unauthenticated (`open`) request within half of it for all of those together.
    fn take(&self, n: usize, open: bool, client: Option<std::net::IpAddr>) -> bool {
        if !self.client_add(client, n, false) {
            return false;
        }
        if open && !add_within(&self.open_used, n, self.limit / 2) {
            self.client_add(client, n, true);
            return false;
        }
        let ok = add_within(&self.used, n, self.limit);
        if !ok {
            self.client_add(client, n, true);
            if open {
                self.open_used.fetch_sub(n, Ordering::AcqRel);
            }
        }
        ok
    }

    fn give(&self, n: usize, open: bool, client: Option<std::net::IpAddr>) {
        self.used.fetch_sub(n, Ordering::AcqRel);
        self.client_add(client, n, true);
        if open {
            self.open_used.fetch_sub(n, Ordering::AcqRel);
        }
    }
}

/// One request's share of the budget; given back when the request is done (the last holder — the
/// body or the middleware — drops it).
pub(super) struct Ticket {
    budget: Arc<InflightBytes>,
    held: AtomicUsize,
    /// A token is configured and the request does not carry it.
    open: bool,
    client: Option<std::net::IpAddr>,
}

impl Ticket {
    pub(super) fn new(budget: Arc<InflightBytes>, open: bool, client: Option<std::net::IpAddr>) -> Ticket {
        Ticket {
            budget,
            held: AtomicUsize::new(0),
            open,
            client,
        }
    }

    /// Takes `n` more bytes for this request; false when the budget (or its part) is spent.
    pub(super) fn take(&self, n: usize) -> bool {
        let ok = self.budget.take(n, self.open, self.client);
        if ok {
            self.held.fetch_add(n, Ordering::AcqRel);
        }
        ok
    }
}

impl Drop for Ticket {
    fn drop(&mut self) {
        self.budget
            .give(self.held.load(Ordering::Acquire), self.open, self.client);
    }
}
