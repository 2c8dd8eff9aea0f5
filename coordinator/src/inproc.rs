//! The coordinator's end of the in-process channel ([`hemifarm_worker::inproc`]): the calls of
//! `hemifarm serve`'s embedded worker slots, answered as the gRPC service answers a remote
//! worker's — the token admitted by the same check ([`work_session::admit`]), the session run
//! by the same code ([`work_session::open`]), scenes read by the same [`grpc::scene_stream`] —
//! with the messages handed over as they are, never encoded. What differs is only what a socket
//! needs: no per-message share of the result budget is taken, since nothing is read from a
//! socket (the worker's outbox is a bounded channel in this process's memory); a tile's whole
//! reservation ([`crate::upload`]) is taken from the same `budget` as every remote tile's.

use crate::farm::Farm;
use crate::grpc;
use crate::inflight::{Budget, Held};
use crate::work_session;
use futures::StreamExt;
use hemifarm_worker::inproc::Call;
use std::sync::Arc;
use tokio::sync::mpsc::UnboundedReceiver;
use tokio_stream::wrappers::ReceiverStream;

/// The peer an in-process session is shown and logged with.
pub const PEER: &str = "in-process";

/// Answers `calls` until every dialer is gone (spawned; returns at once).
pub fn serve(farm: Arc<Farm>, budget: Budget, mut calls: UnboundedReceiver<Call>) {
    tokio::spawn(async move {
        while let Some(call) = calls.recv().await {
            let (farm, budget) = (farm.clone(), budget.clone());
            // A session waits for its hello: each call is answered on its own task.
            tokio::spawn(answer(farm, budget, call));
        }
    });
}

async fn answer(farm: Arc<Farm>, budget: Budget, call: Call) {
    let admit = |token: Option<&str>| work_session::admit(&farm.credentials, &farm.metrics, token, None, || PEER.to_string());
    match call {
        Call::Work { token, outbound, reply } => {
            let opened = match admit(token.as_deref()) {
                Ok(cred) => {
                    let inbound = ReceiverStream::new(outbound).map(Ok);
                    work_session::open(&farm, cred, PEER.to_string(), Held::default(), budget, inbound).await
                }
                Err(status) => Err(status),
            };
            let _ = reply.send(opened);
        }
        Call::StreamScene { token, hash, reply } => {
            let _ = reply.send(admit(token.as_deref()).and_then(|_| grpc::scene_stream(&farm, hash)));
        }
    }
}
