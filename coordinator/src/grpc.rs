//! The coordinator's gRPC side: one `Work` stream per worker session, and the scene transfer
//! (`StreamScene`: the stored file read and sent in 1 MiB chunks, so memory stays flat
//! whatever the scene's size; `GetScene`, the whole file in one message, is kept for workers
//! that predate the stream and refuses scenes over the message limit). A tile's pixels arrive
//! in chunks after its result ([`crate::upload`]), so no message it decodes exceeds
//! [`hemifarm_proto::MAX_WORK_MESSAGE_BYTES`]. It only translates messages; what they mean is
//! the [`Scheduler`]'s business.

use crate::credentials::{Credential, bearer};
use crate::farm::Farm;
use crate::inflight::{Budget, Budgeted, Held};
use crate::logsafe::{Short, Throttle};
use crate::scheduler::WorkerInfo;
use crate::upload::Received;
use futures::{Stream, StreamExt};
use hemifarm_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use hemifarm_proto::v1::{CoordinatorMessage, GetSceneRequest, GetSceneResponse, SceneChunk, WorkerMessage, worker_message};
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio_stream::wrappers::UnboundedReceiverStream;
use tonic::{Request, Response, Status, Streaming};

pub struct WorkerLink {
    farm: Arc<Farm>,
}

type WorkStream = Pin<Box<dyn Stream<Item = Result<CoordinatorMessage, Status>> + Send>>;
type SceneStream = Pin<Box<dyn Stream<Item = Result<SceneChunk, Status>> + Send>>;

/// Chunks read ahead of the worker: enough to keep the connection busy, little memory.
const CHUNKS_AHEAD: usize = 4;
/// The longest worker id, hostname and version a hello may carry (they are shown and logged).
const MAX_HELLO_TEXT: usize = 256;

/// One line a second about refused sessions, and one about streams that ended badly.
static SESSION_LOG: Throttle = Throttle::new(Duration::from_secs(1));
static STREAM_LOG: Throttle = Throttle::new(Duration::from_secs(1));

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

impl WorkerLink {
    /// The stored scene's file, opened, and its size; NOT_FOUND names the hash.
    fn open_scene(&self, hash: &str) -> Result<(std::fs::File, u64), Status> {
        if hash.len() != 64 || !hash.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(Status::invalid_argument(format!("{hash:?} is not a sha256")));
        }
        let path = self.farm.store.scene_path(hash);
        let file = std::fs::File::open(&path).map_err(|e| Status::not_found(format!("scene {hash}: {e}")))?;
        let len = file.metadata().map_err(|e| Status::internal(format!("scene {hash}: {e}")))?.len();
        Ok((file, len))
    }
}

#[tonic::async_trait]
impl Coordinator for WorkerLink {
    type WorkStream = WorkStream;
    type StreamSceneStream = SceneStream;

    async fn work(&self, req: Request<Streaming<WorkerMessage>>) -> Result<Response<WorkStream>, Status> {
        let peer = req.remote_addr().map(|a| a.to_string()).unwrap_or_default();
        let cred = req.extensions().get::<Credential>().cloned().ok_or_else(|| Status::unauthenticated("no worker credential"))?;
        // Each message's share of the result budget, given back once it is handled.
        // Both are set on `/Work` by `Budgeted`, which `service()` and `service_with()` always wrap in.
        let held = req.extensions().get::<Held>().cloned().ok_or_else(|| Status::internal("no result budget share"))?;
        let budget = req.extensions().get::<Budget>().cloned().ok_or_else(|| Status::internal("no result budget"))?;
        let metrics = self.farm.metrics.clone();
        let refuse = |status: Status| {
            metrics.worker_sessions_refused.inc();
            if let Some(suppressed) = SESSION_LOG.allow() {
                tracing::warn!(credential = %cred.id, %peer, suppressed, "worker session refused: {}", status.message());
            }
            status
        };
        let mut inbound = req.into_inner();
        let first = tokio::time::timeout(Duration::from_secs(10), inbound.message())
            .await
            .map_err(|_| refuse(Status::deadline_exceeded("no hello within 10 s")))?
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
        let sched = self.farm.sched.clone();
        let span = tracing::info_span!("session", worker = %Short(&info.worker_id), credential = %cred.id, peer = %info.peer);
        let session = span
            .in_scope(|| sched.connect_as(info, cred.clone(), tx, &hello.unacked_attempts))
            .map_err(|e| refuse(Status::resource_exhausted(e.to_string())))?;
        if hello.queued > 0 {
            sched.set_queued(session, hello.queued);
        }
        let task = async move {
            // A stream that ended badly: counted (when the message was malformed) and told,
            // one line a second.
            let ended = |malformed: bool, why: &dyn std::fmt::Display| {
                if malformed {
                    metrics.worker_messages_malformed.inc();
                }
                if let Some(suppressed) = STREAM_LOG.allow() {
                    tracing::warn!(session, suppressed, "worker stream ended: {why}");
                }
            };
            // The open stream is the heartbeat: when it ends, so does the session.
            loop {
                let m = match inbound.message().await {
                    Ok(Some(m)) => m,
                    Ok(None) => break,
                    Err(status) => {
                        // Over the size limit or not a message: say so, with the limit.
                        let malformed =
                            matches!(status.code(), tonic::Code::OutOfRange | tonic::Code::Internal | tonic::Code::ResourceExhausted);
                        let limit = hemifarm_proto::MAX_WORK_MESSAGE_BYTES;
                        ended(malformed, &format_args!("{} (message limit {limit} bytes)", Short(status.message())));
                        break;
                    }
                };
                // This message's share of the budget: a result's stays taken until the tile
                // is durable, any other's is given back once handled.
                let permit = held.take_one();
                match m.msg {
                    Some(worker_message::Msg::Result(r)) if r.pixel_bytes > 0 || !r.pixels.is_empty() => {
                        drop(permit);
                        match crate::upload::receive(r, &mut inbound, &held, &budget).await {
                            Ok(Received::Tile(r, reservation)) => sched.on_checked_result(session, r, reservation),
                            Ok(Received::Impossible { attempt, why }) => {
                                sched.on_error(session, attempt, format!("result refused: {why}"), None)
                            }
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
        };
        tokio::spawn(tracing::Instrument::instrument(task, span));
        let out = UnboundedReceiverStream::new(rx).map(Ok);
        Ok(Response::new(Box::pin(out)))
    }

    async fn stream_scene(&self, req: Request<GetSceneRequest>) -> Result<Response<SceneStream>, Status> {
        let hash = req.into_inner().hash;
        let (file, total_size) = self.open_scene(&hash)?;
        let (tx, rx) = tokio::sync::mpsc::channel(CHUNKS_AHEAD);
        // A blocking reader thread: file reads are blocking calls, and a full channel (a slow
        // worker) simply parks it. A worker that hangs up closes the channel and ends it.
        tokio::task::spawn_blocking(move || {
            use std::io::Read;
            let mut file = std::io::BufReader::with_capacity(hemifarm_proto::SCENE_CHUNK_BYTES, file);
            let mut offset = 0u64;
            loop {
                let mut data = Vec::with_capacity(hemifarm_proto::SCENE_CHUNK_BYTES);
                let read = (&mut file).take(hemifarm_proto::SCENE_CHUNK_BYTES as u64).read_to_end(&mut data);
                let msg = match read {
                    Ok(0) if offset == total_size => return,
                    Ok(0) => Err(Status::data_loss(format!("scene {hash} ended at byte {offset} of {total_size}"))),
                    Ok(n) => {
                        let chunk = SceneChunk { offset, total_size, data };
                        offset += n as u64;
                        Ok(chunk)
                    }
                    Err(e) => Err(Status::internal(format!("scene {hash}: {e}"))),
                };
                let last = msg.is_err();
                if tx.blocking_send(msg).is_err() || last {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn get_scene(&self, req: Request<GetSceneRequest>) -> Result<Response<GetSceneResponse>, Status> {
        let hash = req.into_inner().hash;
        let (_, len) = self.open_scene(&hash)?;
        // Leave room for the message's own framing under the limit.
        if len > (hemifarm_proto::MAX_MESSAGE_BYTES - 1024) as u64 {
            return Err(Status::resource_exhausted(format!(
                "scene {hash} is {len} bytes, more than one message may carry; fetch it with StreamScene (a newer worker)"
            )));
        }
        let store = self.farm.store.clone();
        let data = tokio::task::spawn_blocking(move || store.read_scene(&hash))
            .await
            .map_err(|_| Status::internal("scene reader panicked"))?
            .map_err(|e| Status::not_found(e.to_string()))?;
        Ok(Response::new(GetSceneResponse { data }))
    }
}

/// [`service_with`] with a budget of its own at the default size.
pub fn service(farm: Arc<Farm>) -> Budgeted<Intercepted<impl tonic::service::Interceptor + Clone>> {
    service_with(farm, Budget::new(crate::inflight::DEFAULT_BUDGET_MB << 20))
}

type Intercepted<I> = tonic::service::interceptor::InterceptedService<CoordinatorServer<WorkerLink>, I>;

/// The service with message limits, the farm's result `budget` (shared by every listener:
/// [`crate::inflight`]) and the worker credential check: every call needs a worker credential
/// (or, in a one-token farm, the token); the credential, or under mutual TLS the client
/// certificate, is the worker's identity ([`crate::credentials`]).
pub fn service_with(farm: Arc<Farm>, budget: Budget) -> Budgeted<Intercepted<impl tonic::service::Interceptor + Clone>> {
    let creds = Arc::new(farm.credentials.clone());
    let metrics = farm.metrics.clone();
    let server = CoordinatorServer::new(WorkerLink { farm })
        .max_decoding_message_size(hemifarm_proto::MAX_WORK_MESSAGE_BYTES)
        .max_encoding_message_size(hemifarm_proto::MAX_MESSAGE_BYTES);
    let check = move |mut req: Request<()>| -> Result<Request<()>, Status> {
        let given = bearer(req.metadata().get("authorization").and_then(|v| v.to_str().ok()));
        let certs = req.peer_certs();
        let leaf = certs.as_ref().and_then(|c| c.first()).map(|c| c.as_ref());
        match creds.worker(given, leaf) {
            Ok(c) => {
                req.extensions_mut().insert(c);
                Ok(req)
            }
            Err(e) => {
                metrics.worker_sessions_refused.inc();
                if let Some(suppressed) = SESSION_LOG.allow() {
                    let peer = req.remote_addr().map(|a| a.to_string()).unwrap_or_default();
                    tracing::warn!(%peer, suppressed, "worker call refused: {e}");
                }
                Err(Status::unauthenticated(e.to_string()))
            }
        }
    };
    Budgeted::new(tonic::service::interceptor::InterceptedService::new(server, check), budget)
}
