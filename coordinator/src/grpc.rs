//! The coordinator's gRPC side: one `Work` stream per worker session (its messages handled by
//! [`crate::work_session`], as the in-process worker's are), and the scene transfer
//! (`StreamScene`: the stored file read and sent in 1 MiB chunks, so memory stays flat
//! whatever the scene's size; `GetScene`, the whole file in one message, is kept for workers
//! that predate the stream and refuses scenes over the message limit). A tile's pixels arrive
//! in chunks after its result ([`crate::upload`]), so no message it decodes exceeds
//! [`hemifarm_proto::MAX_WORK_MESSAGE_BYTES`]. It only translates messages; what they mean is
//! the [`Scheduler`]'s business.

use crate::credentials::{Credential, bearer};
use crate::farm::Farm;
use crate::inflight::{Budget, Budgeted, Held};
use crate::work_session;
use futures::{Stream, StreamExt};
use hemifarm_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use hemifarm_proto::v1::{CoordinatorMessage, GetSceneRequest, GetSceneResponse, SceneChunk, WorkerMessage};
use std::pin::Pin;
use std::sync::Arc;
use tokio_stream::wrappers::UnboundedReceiverStream;
use tonic::{Request, Response, Status, Streaming};

pub struct WorkerLink {
    farm: Arc<Farm>,
}

type WorkStream = Pin<Box<dyn Stream<Item = Result<CoordinatorMessage, Status>> + Send>>;
/// A scene's chunks, for `StreamScene` and the in-process worker's call of it.
pub type SceneStream = Pin<Box<dyn Stream<Item = Result<SceneChunk, Status>> + Send>>;

/// Chunks read ahead of the worker: enough to keep the connection busy, little memory.
const CHUNKS_AHEAD: usize = 4;

/// The stored scene's file, opened, and its size; NOT_FOUND names the hash.
fn open_scene(farm: &Farm, hash: &str) -> Result<(std::fs::File, u64), Status> {
    if hash.len() != 64 || !hash.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(Status::invalid_argument(format!("{hash:?} is not a sha256")));
    }
    let path = farm.store.scene_path(hash);
    let file = std::fs::File::open(&path).map_err(|e| Status::not_found(format!("scene {hash}: {e}")))?;
    let len = file.metadata().map_err(|e| Status::internal(format!("scene {hash}: {e}")))?.len();
    Ok((file, len))
}

/// Scene `hash`'s stored file in chunks of [`hemifarm_proto::SCENE_CHUNK_BYTES`], read by a
/// blocking thread a few chunks ahead of the reader.
pub fn scene_stream(farm: &Farm, hash: String) -> Result<SceneStream, Status> {
    let (file, total_size) = open_scene(farm, &hash)?;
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
    Ok(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx)))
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
        let rx = work_session::open(&self.farm, cred, peer, held, budget, req.into_inner()).await?;
        Ok(Response::new(Box::pin(UnboundedReceiverStream::new(rx).map(Ok))))
    }

    async fn stream_scene(&self, req: Request<GetSceneRequest>) -> Result<Response<SceneStream>, Status> {
        Ok(Response::new(scene_stream(&self.farm, req.into_inner().hash)?))
    }

    async fn get_scene(&self, req: Request<GetSceneRequest>) -> Result<Response<GetSceneResponse>, Status> {
        let hash = req.into_inner().hash;
        let (_, len) = open_scene(&self.farm, &hash)?;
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
        let peer = || req.remote_addr().map(|a| a.to_string()).unwrap_or_default();
        let c = work_session::admit(&creds, &metrics, given, leaf, peer)?;
        req.extensions_mut().insert(c);
        Ok(req)
    };
    Budgeted::new(tonic::service::interceptor::InterceptedService::new(server, check), budget)
}
