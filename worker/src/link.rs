//! What a worker's session runs over: a gRPC connection to the coordinator (`hemifarm-worker`,
//! any remote node) or the in-process channel ([`crate::inproc`], `hemifarm serve`'s embedded
//! slots). Both carry the same messages and both calls of the protocol the session uses (`Work`
//! and `StreamScene`, with the worker's token), so [`crate::service`] is one session for both.

use crate::connect::{Auth, ServiceError};
use crate::inproc::{Dialer, SceneChunks};
use futures::StreamExt;
use hemifarm_proto::v1::coordinator_client::CoordinatorClient;
use hemifarm_proto::v1::{CoordinatorMessage, GetSceneRequest, WorkerMessage};
use std::pin::Pin;
use tokio::sync::mpsc;
use tokio_stream::wrappers::{ReceiverStream, UnboundedReceiverStream};
use tonic::Status;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

/// The worker's gRPC client (with its token interceptor).
pub type Client = CoordinatorClient<InterceptedService<Channel, Auth>>;

/// The coordinator's messages of one session.
pub type Inbound = Pin<Box<dyn futures::Stream<Item = Result<CoordinatorMessage, Status>> + Send>>;

/// How to reach the coordinator, once per session (the endpoint boxed: it is large, the
/// in-process dialer a pointer).
#[derive(Clone, Debug)]
pub enum Dial {
    Grpc { endpoint: Box<Endpoint>, auth: Auth },
    InProcess { dialer: Dialer, token: Option<String> },
}

/// One session's way to the coordinator (cheap to clone: each tile's task holds one to fetch
/// its scene).
#[derive(Clone, Debug)]
pub enum Link {
    Grpc(Client),
    InProcess { dialer: Dialer, token: Option<String> },
}

impl Dial {
    pub async fn connect(&self) -> Result<Link, ServiceError> {
        Ok(match self {
            Dial::Grpc { endpoint, auth } => {
                let channel = endpoint.connect().await?;
                Link::Grpc(
                    CoordinatorClient::with_interceptor(channel, auth.clone())
                        .max_decoding_message_size(hemifarm_proto::MAX_MESSAGE_BYTES)
                        .max_encoding_message_size(hemifarm_proto::MAX_MESSAGE_BYTES),
                )
            }
            Dial::InProcess { dialer, token } => Link::InProcess { dialer: dialer.clone(), token: token.clone() },
        })
    }
}

impl Link {
    /// Opens the `Work` stream: `outbound` carries this worker's messages (its hello first).
    pub async fn work(&self, outbound: mpsc::Receiver<WorkerMessage>) -> Result<Inbound, Status> {
        match self {
            Link::Grpc(client) => {
                let inbound = client.clone().work(ReceiverStream::new(outbound)).await?.into_inner();
                Ok(Box::pin(inbound))
            }
            Link::InProcess { dialer, token } => {
                let inbound = dialer.work(token.clone(), outbound).await?;
                Ok(Box::pin(UnboundedReceiverStream::new(inbound).map(Ok)))
            }
        }
    }

    /// Scene `hash`'s bytes, in chunks (`StreamScene`).
    pub async fn stream_scene(&self, hash: &str) -> Result<SceneChunks, Status> {
        match self {
            Link::Grpc(client) => {
                let chunks = client.clone().stream_scene(GetSceneRequest { hash: hash.into() }).await?.into_inner();
                Ok(Box::pin(chunks))
            }
            Link::InProcess { dialer, token } => dialer.stream_scene(token.clone(), hash).await,
        }
    }
}
