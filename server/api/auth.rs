//! Who may do what, in one place: every route and `take_control` ask here.
//!
//! - The loopback rule: clients on this machine need no token, unless `--token-on-loopback`.
//! - The token: from `?token=` or `Authorization: Bearer`, compared in constant time.
//! - Guessers are slowed and logged, never the right token refused: a wrong token is
//!   counted per address and globally (bounded memory, pruned), and its answer is delayed
//!   more the more wrong ones came; the right token is accepted at once whatever happened
//!   before, so an attacker on the network cannot lock the operator out.
//!
//! [`Viewer`], [`Operator`] and [`RobotAgent`] are axum extractors for the routes.

use super::{ApiError, ApiState};
use axum::extract::{ConnectInfo, FromRequestParts};
use axum::http::{header, request::Parts, StatusCode};
use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// What a request wants to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Watch: the dashboard, telemetry, the camera.
    View,
    /// Act: drive, take control, predict, patch the terrain, reset the e-stop.
    Control,
    /// Be the robot (`/robot`): the token from every address.
    Robot,
}

/// Wrong tokens per address and in all, and how much to slow the next answer.
pub struct Guessers {
    per_address: Mutex<HashMap<IpAddr, Failures>>,
    global: Mutex<Failures>,
    /// Wrong-token answers being delayed now; past [`Guessers::MAX_DELAYED`] they get a 429
    /// at once (only wrong tokens ever wait or get one).
    delayed: std::sync::atomic::AtomicUsize,
}

#[derive(Debug, Clone, Copy)]
struct Failures {
    count: u32,
    since: Instant,
    /// Failures not yet logged, and when the last log line was written.
    unlogged: u32,
    logged: Option<Instant>,
}

impl Failures {
    fn new(now: Instant) -> Self {
        Self {
            count: 0,
            since: now,
            unlogged: 0,
            logged: None,
        }
    }
}

impl Default for Guessers {
    fn default() -> Self {
        Self {
            per_address: Mutex::new(HashMap::new()),
            global: Mutex::new(Failures::new(Instant::now())),
            delayed: Default::default(),
        }
    }
}

/// What to do with a wrong token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Penalty {
    /// Wait this long before answering.
    pub delay: Duration,
    /// A log line to write now (rate-limited), if any.
    pub log: Option<String>,
}

impl Guessers {
    /// Failures are counted over this window, per address and in all.
    pub const WINDOW: Duration = Duration::from_secs(60);
    /// Wrong tokens from one address within the window before answers slow down.
    pub const FREE_FAILURES: u32 = 5;
    /// The longest delay of one answer.
    pub const MAX_DELAY: Duration = Duration::from_secs(5);
    /// Addresses remembered at most (oldest forgotten first).
    pub const MAX_ADDRESSES: usize = 4096;
    /// Wrong-token answers delayed at once at most.
    pub const MAX_DELAYED: usize = 64;
    /// Wrong tokens in all within the window beyond which every wrong answer waits the
    /// longest delay (many addresses guessing together).
    pub const GLOBAL_SLOW: u32 = 200;
    /// One log line per address per this long, with the count since the last.
    pub const LOG_EVERY: Duration = Duration::from_secs(10);

    /// A wrong token from `ip` at `now`: counted, and how to answer.
    pub fn failed(&self, ip: IpAddr, what: &str, now: Instant) -> Penalty {
        let global = {
            let Ok(mut g) = self.global.lock() else {
                return Penalty {
                    delay: Self::MAX_DELAY,
                    log: None,
                };
            };
            if now.duration_since(g.since) >= Self::WINDOW {
                *g = Failures::new(now);
            }
            g.count += 1;
            g.count
        };
        let Ok(mut map) = self.per_address.lock() else {
            return Penalty {
                delay: Self::MAX_DELAY,
                log: None,
            };
        };
        if map.len() >= Self::MAX_ADDRESSES && !map.contains_key(&ip) {
            map.retain(|_, f| now.duration_since(f.since) < Self::WINDOW);
            if map.len() >= Self::MAX_ADDRESSES {
                if let Some(oldest) = map.iter().min_by_key(|(_, f)| f.since).map(|(k, _)| *k) {
                    map.remove(&oldest);
                }
            }
        }
        let f = map.entry(ip).or_insert_with(|| Failures::new(now));
        if now.duration_since(f.since) >= Self::WINDOW {
            *f = Failures {
                logged: f.logged,
                unlogged: f.unlogged,
                ..Failures::new(now)
            };
        }
        f.count += 1;
        f.unlogged += 1;
        let log = if f
            .logged
            .is_none_or(|at| now.duration_since(at) >= Self::LOG_EVERY)
        {
            let line = if f.unlogged == 1 {
                format!("wrong or missing token from {ip} ({what})")
            } else {
                format!(
                    "{} wrong or missing tokens from {ip} in the last {} s (latest: {what}); answers are slowed",
                    f.unlogged,
                    f.logged
                        .map_or(Self::LOG_EVERY, |at| now.duration_since(at))
                        .as_secs()
                )
            };
            f.logged = Some(now);
            f.unlogged = 0;
            Some(line)
        } else {
            None
        };
        let extra = f.count.saturating_sub(Self::FREE_FAILURES);
        let mut delay = if extra == 0 {
            Duration::ZERO
        } else {
            Duration::from_millis(250)
                .saturating_mul(1u32 << extra.min(8).saturating_sub(1))
                .min(Self::MAX_DELAY)
        };
        if global > Self::GLOBAL_SLOW {
            delay = Self::MAX_DELAY;
        }
        Penalty { delay, log }
    }

    /// Addresses remembered now.
    pub fn addresses(&self) -> usize {
        self.per_address.lock().map_or(0, |m| m.len())
    }
}

/// Byte strings equal, in time that does not depend on where they differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Whether `peer` may do `need` without a token.
pub fn exempt(s: &ApiState, peer: IpAddr, need: Need) -> bool {
    let local = peer.is_loopback() && !s.token_on_loopback;
    match need {
        Need::View => local || s.viewers_without_token,
        Need::Control => local,
        Need::Robot => false,
    }
}

/// A refusal and how long to hold it back (the guesser's penalty).
pub struct Refusal {
    pub error: ApiError,
    pub delay: Duration,
}

/// Holds one of the [`Guessers::MAX_DELAYED`] places while a refusal waits; given back
/// however the wait ends (a client that hangs up mid-wait included).
struct DelayedPlace<'a>(&'a std::sync::atomic::AtomicUsize);

impl Drop for DelayedPlace<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, std::sync::atomic::Ordering::AcqRel);
    }
}

/// The one check: `given` (a token or none) lets `peer` do `need`, or the error to answer
/// with, after the guesser's delay. `what` names the endpoint in the log.
pub async fn check(
    s: &ApiState,
    peer: IpAddr,
    given: Option<&str>,
    need: Need,
    what: &str,
) -> Result<(), ApiError> {
    let Err(refusal) = verdict(s, peer, given, need, what) else {
        return Ok(());
    };
    if refusal.delay.is_zero() {
        return Err(refusal.error);
    }
    use std::sync::atomic::Ordering;
    if s.guessers.delayed.fetch_add(1, Ordering::AcqRel) >= Guessers::MAX_DELAYED {
        s.guessers.delayed.fetch_sub(1, Ordering::AcqRel);
        return Err(ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "rate_limited",
            "too many wrong tokens: slow down (the right token is always accepted)",
        ));
    }
    let _place = DelayedPlace(&s.guessers.delayed);
    tokio::time::sleep(refusal.delay).await;
    Err(refusal.error)
}

/// [`check`] without waiting: the refusal and its delay, for callers that must not stop
/// (a websocket session keeps reading its e-stops while a refusal waits).
pub fn verdict(
    s: &ApiState,
    peer: IpAddr,
    given: Option<&str>,
    need: Need,
    what: &str,
) -> Result<(), Refusal> {
    if exempt(s, peer, need) {
        return Ok(());
    }
    if given.is_some_and(|t| constant_time_eq(t.as_bytes(), s.token.as_bytes())) {
        return Ok(());
    }
    let penalty = s.guessers.failed(peer, what, Instant::now());
    if let Some(line) = &penalty.log {
        tracing::warn!("{line}");
    }
    let refused = ApiError::new(
        StatusCode::UNAUTHORIZED,
        "unauthorized",
        match need {
            Need::View => "watching from another machine needs the token printed at start-up: open /?token=...",
            Need::Control => "this needs the token printed at start-up (?token=..., Authorization: Bearer ..., or the token field)",
            Need::Robot => "the robot link needs the token the server prints at start-up: /robot?token=...",
        },
    );
    Err(Refusal {
        error: refused,
        delay: penalty.delay,
    })
}

/// The tokens a request carries: `?token=` and `Authorization: Bearer` (the scheme in any
/// case); either may be the right one.
pub fn tokens_of(parts: &Parts) -> (Option<String>, Option<String>) {
    let query = axum::extract::Query::<HashMap<String, String>>::try_from_uri(&parts.uri)
        .ok()
        .and_then(|q| q.0.get("token").cloned());
    let bearer = parts
        .headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| {
            let (scheme, token) = v.trim().split_once(' ')?;
            scheme
                .eq_ignore_ascii_case("bearer")
                .then(|| token.trim().to_string())
        });
    (query, bearer)
}

async fn extract(parts: &mut Parts, s: &ApiState, need: Need) -> Result<IpAddr, ApiError> {
    let peer = parts
        .extensions
        .get::<ConnectInfo<SocketAddr>>()
        .map(|c| c.0.ip())
        .ok_or_else(|| {
            ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                "the server was started without peer addresses",
            )
        })?;
    let (query, bearer) = tokens_of(parts);
    let right = |t: &Option<String>| {
        t.as_deref()
            .is_some_and(|t| constant_time_eq(t.as_bytes(), s.token.as_bytes()))
    };
    // The right one of the two, else whichever was given (counted as a guess).
    let given = if right(&bearer) {
        bearer
    } else {
        query.or(bearer)
    };
    let what = parts.uri.path().to_string();
    check(s, peer, given.as_deref(), need, &what).await?;
    Ok(peer)
}

macro_rules! extractor {
    ($name:ident, $need:expr, $doc:literal) => {
        #[doc = $doc]
        pub struct $name(pub IpAddr);

        impl FromRequestParts<ApiState> for $name {
            type Rejection = ApiError;
            async fn from_request_parts(
                parts: &mut Parts,
                s: &ApiState,
            ) -> Result<Self, Self::Rejection> {
                extract(parts, s, $need).await.map($name)
            }
        }
    };
}

extractor!(
    Viewer,
    Need::View,
    "A request allowed to watch (its peer address)."
);
extractor!(
    Operator,
    Need::Control,
    "A request allowed to act (its peer address)."
);
extractor!(
    RobotAgent,
    Need::Robot,
    "A robot agent with the token (its peer address)."
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_compare_exactly() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"abcd"));
        assert!(constant_time_eq(b"", b""));
    }

    #[test]
    fn guessers_are_slowed_more_and_more_and_logged_at_a_bounded_rate() {
        let g = Guessers::default();
        let ip = IpAddr::from([10, 0, 0, 7]);
        let t0 = Instant::now();
        let mut logs = 0;
        let mut delays = Vec::new();
        for k in 0..12u64 {
            let p = g.failed(ip, "/ws", t0 + Duration::from_millis(k));
            logs += p.log.is_some() as usize;
            delays.push(p.delay);
        }
        assert!(delays[..5].iter().all(|d| d.is_zero()), "{delays:?}");
        assert!(delays[5] > Duration::ZERO && delays.windows(2).all(|w| w[1] >= w[0]));
        assert_eq!(*delays.last().unwrap(), Guessers::MAX_DELAY);
        assert_eq!(logs, 1, "one line per address per 10 s");
        let later = g.failed(ip, "/ws", t0 + Duration::from_secs(11));
        assert!(later
            .log
            .unwrap()
            .starts_with("12 wrong or missing tokens from 10.0.0.7"));
        // Other addresses start fresh; after the window the address does too.
        assert!(g
            .failed(IpAddr::from([10, 0, 0, 8]), "/ws", t0)
            .delay
            .is_zero());
        assert!(g
            .failed(ip, "/ws", t0 + Duration::from_secs(130))
            .delay
            .is_zero());
    }

    #[test]
    fn memory_is_bounded_whatever_the_number_of_addresses() {
        let g = Guessers::default();
        let t0 = Instant::now();
        for k in 0..(Guessers::MAX_ADDRESSES as u32 + 5000) {
            g.failed(IpAddr::from(k.to_be_bytes()), "/ws", t0);
        }
        assert!(g.addresses() <= Guessers::MAX_ADDRESSES);
    }
}
