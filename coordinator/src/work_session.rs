//! One worker's `Work` session, whatever carries it: a gRPC stream ([`crate::grpc`], every
//! remote worker) or the in-process channel ([`crate::inproc`], `hemifarm serve`'s embedded
//! slots). The worker's credential is checked by [`admit`], its hello by [`check_hello`], and
//! every message after it goes through the same loop to the [`Scheduler`](crate::scheduler) —
//! a tile's pixels through [`crate::upload`]'s checks — so there is one tile path: the same
//! leases, result checks, durability before the acknowledgement, metrics and drain.

use crate::credentials::{Credential, Credentials};
use crate::farm::Farm;
use crate::inflight::{Budget, Held};
use crate::logsafe::{Short, Throttle};
use crate::metrics::Metrics;
use crate::scheduler::WorkerInfo;
use crate::upload::{Inbound, Received};
use futures::StreamExt;
use hemifarm_proto::v1::{CoordinatorMessage, worker_message};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc::UnboundedReceiver;
use tonic::Status;

/// The longest worker id, hostname and version a hello may carry (they are shown and logged).
const MAX_HELLO_TEXT: usize = 256;
/// How long a new session may take to say hello.
const HELLO_WITHIN: Duration = Duration::from_secs(10);

/// One line a second about refused sessions, and one about streams that ended badly.
static SESSION_LOG: Throttle = Throttle::new(Duration::from_secs(1));
static STREAM_LOG: Throttle = Throttle::new(Duration::from_secs(1));

/// The worker presenting `given` (its bearer token) and, under mutual TLS, the DER of its
/// client `leaf` certificate; a refusal is counted and told (one line a second).
pub fn admit(
    creds: &Credentials,
    metrics: &Metrics,
    given: Option<&str>,
    leaf: Option<&[u8]>,
    peer: impl FnOnce() -> String,
) -> Result<Credential, Status> {
    creds.worker(given, leaf).map_err(|e| {
        metrics.worker_sessions_refused.inc();
        if let Some(suppressed) = SESSION_LOG.allow() {
            tracing::warn!(peer = %peer(), suppressed, "worker call refused: {e}");
        }
        Status::unauthenticated(e.to_string())
    })
}

/// Why a hello is refused, before the scheduler sees it.
fn check_hello(h: &hemifarm_proto::v1::Hello) -> Result<(), String> {
    if h.slots == 0 || h.slots > 1024 {
        return Err(format!("slots {} must be within 1..=1024", h.slots));
    }
    for (name, v) in [("worker_id", &h.worker_id), ("hostname", &h.hostname), ("version", &h.version)] {
        if v.len() > MAX_HELLO_TEXT {
            return Err(format!("{name} is {} bytes, more than {MAX_HELLO_TEXT}", v.len()));
        }
    }
    if h.worker_id.is_empty() {
        return Err("worker_id is empty".into());
    }
    hemifarm_worker::tags::check(&h.tags)
}

/// Opens the session of an admitted worker: waits for its hello, connects it to the scheduler
/// and spawns the loop that hands its messages on; returns the coordinator's messages to it.
/// `held` is the stream's per-message share of the result `budget` (empty in-process, where
/// nothing is read from a socket: [`crate::inflight`]); a tile's whole reservation is taken
/// from `budget` either way.
pub async fn open(
    farm: &Arc<Farm>,
    cred: Credential,
    peer: String,
    held: Held,
    budget: Budget,
    mut inbound: impl Inbound,
) -> Result<UnboundedReceiver<CoordinatorMessage>, Status> {
    let metrics = farm.metrics.clone();
    let refuse = |status: Status| {
        metrics.worker_sessions_refused.inc();
        if let Some(suppressed) = SESSION_LOG.allow() {
            tracing::warn!(credential = %cred.id, %peer, suppressed, "worker session refused: {}", status.message());
        }
        status
    };
    let first = tokio::time::timeout(HELLO_WITHIN, inbound.next())
        .await
        .map_err(|_| refuse(Status::deadline_exceeded("no hello within 10 s")))?
        .transpose()
        .map_err(&refuse)?;
    held.release_one();
    let Some(worker_message::Msg::Hello(hello)) = first.and_then(|m| m.msg) else {
        return Err(refuse(Status::invalid_argument("the first message must be a hello")));
    };
    check_hello(&hello).map_err(|e| refuse(Status::invalid_argument(e)))?;
    let info = WorkerInfo {
        worker_id: hello.worker_id,
        hostname: hello.hostname,
        version: hello.version,
        slots: hello.slots,
        peer: peer.clone(),
        tags: hello.tags.clone(),
    };
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let sched = farm.sched.clone();
    let span = tracing::info_span!("session", worker = %Short(&info.worker_id), credential = %cred.id, peer = %info.peer);
    let session = span
        .in_scope(|| sched.connect_as(info, cred.clone(), tx, &hello.unacked_attempts))
        .map_err(|e| refuse(Status::resource_exhausted(e.to_string())))?;
    if hello.queued > 0 {
        sched.set_queued(session, hello.queued);
    }
    let task = serve(sched, metrics.clone(), session, held, budget, inbound);
    tokio::spawn(tracing::Instrument::instrument(task, span));
    Ok(rx)
}

/// Hands a connected session's messages to the scheduler until the stream ends (the open
/// stream is the heartbeat: when it ends, so does the session).
async fn serve(
    sched: Arc<crate::scheduler::Scheduler>,
    metrics: Arc<Metrics>,
    session: u64,
    held: Held,
    budget: Budget,
    mut inbound: impl Inbound,
) {
    // A stream that ended badly: counted (when the message was malformed) and told, one line
    // a second.
    let ended = |malformed: bool, why: &dyn std::fmt::Display| {
        if malformed {
            metrics.worker_messages_malformed.inc();
        }
        if let Some(suppressed) = STREAM_LOG.allow() {
            tracing::warn!(session, suppressed, "worker stream ended: {why}");
        }
    };
    loop {
        let m = match inbound.next().await {
            Some(Ok(m)) => m,
            None => break,
            Some(Err(status)) => {
                // Over the size limit or not a message: say so, with the limit.
                let malformed = matches!(status.code(), tonic::Code::OutOfRange | tonic::Code::Internal | tonic::Code::ResourceExhausted);
                let limit = hemifarm_proto::MAX_WORK_MESSAGE_BYTES;
                ended(malformed, &format_args!("{} (message limit {limit} bytes)", Short(status.message())));
                break;
            }
        };
        // This message's share of the budget: a result's stays taken until the tile is
        // durable, any other's is given back once handled.
        let permit = held.take_one();
        match m.msg {
            Some(worker_message::Msg::Result(r)) if r.pixel_bytes > 0 || !r.pixels.is_empty() => {
                drop(permit);
                match crate::upload::receive(r, &mut inbound, &held, &budget).await {
                    Ok(Received::Tile(r, reservation)) => sched.on_checked_result(session, r, reservation),
                    Ok(Received::Impossible { attempt, why }) => sched.on_error(session, attempt, format!("result refused: {why}"), None),
                    Err(e) => {
                        ended(true, &e);
                        break;
                    }
                }
            }
            Some(worker_message::Msg::Result(r)) => sched.on_result_held(session, r, permit),
            Some(worker_message::Msg::Chunk(c)) => {
                ended(true, &format_args!("a chunk for attempt {} with no result before it", c.attempt_id));
                break;
            }
            Some(worker_message::Msg::Progress(p)) => sched.on_progress(session, p.attempt_id),
            Some(worker_message::Msg::Error(e)) => sched.on_error(session, e.attempt_id, e.message, None),
            Some(worker_message::Msg::Hello(_)) | None => {}
        }
    }
    sched.disconnect(session);
}
