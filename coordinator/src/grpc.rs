//! The coordinator's gRPC side: one `Work` stream per worker session, and `GetScene`.
//! It only translates messages; what they mean is the [`Scheduler`]'s business.

use crate::farm::Farm;
use crate::http::auth::{bearer, token_matches};
use crate::scheduler::WorkerInfo;
use futures::{Stream, StreamExt};
use hemifarm_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use hemifarm_proto::v1::{CoordinatorMessage, GetSceneRequest, GetSceneResponse, WorkerMessage, worker_message};
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio_stream::wrappers::UnboundedReceiverStream;
use tonic::{Request, Response, Status, Streaming};

pub struct WorkerLink {
    farm: Arc<Farm>,
}

type WorkStream = Pin<Box<dyn Stream<Item = Result<CoordinatorMessage, Status>> + Send>>;

#[tonic::async_trait]
impl Coordinator for WorkerLink {
    type WorkStream = WorkStream;

    async fn work(&self, req: Request<Streaming<WorkerMessage>>) -> Result<Response<WorkStream>, Status> {
        let peer = req.remote_addr().map(|a| a.to_string()).unwrap_or_default();
        let mut inbound = req.into_inner();
        let first = tokio::time::timeout(Duration::from_secs(10), inbound.message())
            .await
            .map_err(|_| Status::deadline_exceeded("no hello within 10 s"))??;
        let Some(worker_message::Msg::Hello(hello)) = first.and_then(|m| m.msg) else {
            return Err(Status::invalid_argument("the first message must be a hello"));
        };
        if hello.slots == 0 || hello.slots > 1024 {
            return Err(Status::invalid_argument(format!("slots {} must be within 1..=1024", hello.slots)));
        }
        let info = WorkerInfo { worker_id: hello.worker_id, hostname: hello.hostname, version: hello.version, slots: hello.slots, peer };
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let sched = self.farm.sched.clone();
        let span = tracing::info_span!("session", worker = %info.worker_id, peer = %info.peer);
        let session = span.in_scope(|| sched.connect(info, tx, &hello.unacked_attempts));
        let task = async move {
            // The open stream is the heartbeat: when it ends, so does the session.
            while let Ok(Some(m)) = inbound.message().await {
                match m.msg {
                    Some(worker_message::Msg::Result(r)) => sched.on_result(session, r),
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

    async fn get_scene(&self, req: Request<GetSceneRequest>) -> Result<Response<GetSceneResponse>, Status> {
        let hash = req.into_inner().hash;
        let store = self.farm.store.clone();
        let data = tokio::task::spawn_blocking(move || store.read_scene(&hash))
            .await
            .map_err(|_| Status::internal("scene reader panicked"))?
            .map_err(|e| Status::not_found(e.to_string()))?;
        Ok(Response::new(GetSceneResponse { data }))
    }
}

/// The service with message limits and, when the farm has a token, the token check.
pub fn service(
    farm: Arc<Farm>,
) -> tonic::service::interceptor::InterceptedService<CoordinatorServer<WorkerLink>, impl tonic::service::Interceptor + Clone> {
    let token = farm.token.clone();
    let server = CoordinatorServer::new(WorkerLink { farm })
        .max_decoding_message_size(hemifarm_proto::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(hemifarm_proto::MAX_MESSAGE_BYTES);
    let check = move |req: Request<()>| -> Result<Request<()>, Status> {
        let Some(t) = &token else {
            return Ok(req);
        };
        let given = bearer(req.metadata().get("authorization").and_then(|v| v.to_str().ok())).unwrap_or("");
        if token_matches(t, given) { Ok(req) } else { Err(Status::unauthenticated("a valid farm token is required")) }
    };
    tonic::service::interceptor::InterceptedService::new(server, check)
}
