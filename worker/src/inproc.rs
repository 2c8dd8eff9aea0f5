//! The in-process channel between `hemifarm serve`'s embedded worker slots and the coordinator
//! of the same process: the protocol's own messages (the prost structs of `hemifarm.proto`)
//! handed over through tokio channels, never encoded, instead of a loopback gRPC connection
//! (HTTP/2 framing, protobuf, a connection task and its wakeups per message:
//! docs/FARM_BENCHMARKS.md §5, "Not removed this round").
//!
//! It is a transport, not a second protocol: a [`Call`] is what a gRPC call would be (the
//! `Work` stream, `StreamScene`), with the bearer token the call would carry, and the
//! coordinator answers it with the same session code and the same checks as a remote worker's
//! (coordinator `work_session`): the token is checked, the hello vetted, every result's
//! pixels arrive as `TileChunk`s and are checked value by value. Only the encoding is gone.

use hemifarm_proto::v1::{CoordinatorMessage, SceneChunk, WorkerMessage};
use std::pin::Pin;
use tokio::sync::{mpsc, oneshot};
use tonic::Status;

/// A scene's chunks, as `StreamScene` yields them.
pub type SceneChunks = Pin<Box<dyn futures::Stream<Item = Result<SceneChunk, Status>> + Send>>;

/// One call of an in-process worker, as the coordinator receives it.
pub enum Call {
    /// The `Work` session: the worker's messages come on `outbound` (its hello first); the
    /// coordinator's reply is its own messages' channel, or why the session is refused.
    Work {
        token: Option<String>,
        outbound: mpsc::Receiver<WorkerMessage>,
        reply: oneshot::Sender<Result<mpsc::UnboundedReceiver<CoordinatorMessage>, Status>>,
    },
    /// `StreamScene`: scene `hash`'s bytes in chunks.
    StreamScene { token: Option<String>, hash: String, reply: oneshot::Sender<Result<SceneChunks, Status>> },
}

/// The worker's end: places calls (cheap to clone, one per slot task).
#[derive(Clone, Debug)]
pub struct Dialer(mpsc::UnboundedSender<Call>);

/// A dialer and the coordinator's end of its calls.
pub fn channel() -> (Dialer, mpsc::UnboundedReceiver<Call>) {
    let (tx, rx) = mpsc::unbounded_channel();
    (Dialer(tx), rx)
}

/// What a call gets when nobody answers it.
fn gone() -> Status {
    Status::unavailable("the in-process coordinator is not answering")
}

impl Dialer {
    /// Opens a `Work` session: `outbound` carries the worker's messages, the result the
    /// coordinator's.
    pub async fn work(
        &self,
        token: Option<String>,
        outbound: mpsc::Receiver<WorkerMessage>,
    ) -> Result<mpsc::UnboundedReceiver<CoordinatorMessage>, Status> {
        let (reply, answer) = oneshot::channel();
        self.0.send(Call::Work { token, outbound, reply }).map_err(|_| gone())?;
        answer.await.map_err(|_| gone())?
    }

    /// Asks for scene `hash`'s chunks.
    pub async fn stream_scene(&self, token: Option<String>, hash: &str) -> Result<SceneChunks, Status> {
        let (reply, answer) = oneshot::channel();
        self.0.send(Call::StreamScene { token, hash: hash.to_string(), reply }).map_err(|_| gone())?;
        answer.await.map_err(|_| gone())?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_call_nobody_answers_is_unavailable_not_a_hang() {
        let (dialer, calls) = channel();
        drop(calls);
        let (_tx, rx) = mpsc::channel(1);
        let e = dialer.work(None, rx).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unavailable);
        let (dialer, mut calls) = channel();
        let answered = tokio::spawn(async move {
            // A coordinator that drops the reply unanswered.
            let call = calls.recv().await;
            assert!(matches!(call, Some(Call::StreamScene { ref hash, .. }) if hash == "h"));
        });
        let e = match dialer.stream_scene(Some("t".into()), "h").await {
            Err(e) => e,
            Ok(_) => panic!("a dropped reply gave a scene"),
        };
        assert_eq!(e.code(), tonic::Code::Unavailable);
        answered.await.unwrap();
    }
}
