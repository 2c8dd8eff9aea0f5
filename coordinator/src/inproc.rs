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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::credentials::Credentials;
    use crate::farm::{Limits, NewJob};
    use hemifarm_proto::v1::{Assignment, CoordinatorMessage, Hello, TileChunk, WorkerMessage, coordinator_message, worker_message};
    use hemifarm_render::{RenderSettings, Scene};
    use std::time::Duration;
    use tokio::sync::mpsc;
    use tonic::Code;

    const TINY: &[u8] = include_bytes!("../../tests/scenes/tiny.gltf");

    /// A farm with an API token and the embedded worker's secret, a 16×16 job of tiny.gltf in
    /// 8×8 tiles, and the in-process channel answered.
    async fn farm(dir: &std::path::Path) -> (Arc<Farm>, String, hemifarm_worker::inproc::Dialer, String) {
        // A worker token besides the API token: the API token then admits no worker.
        let mut creds = Credentials::new(Some("api-token".into()), &["remote-token".into()]);
        let secret = creds.add_local();
        let farm = Farm::open_with(dir, Duration::from_secs(30), Limits::default(), creds).unwrap();
        let hash = farm.store.put_scene(TINY).unwrap();
        let settings = RenderSettings { width: Some(16), height: Some(16), spp: Some(1), ..RenderSettings::default() };
        let new = NewJob {
            scene_hash: hash.clone(),
            triangles: 1,
            warnings: vec![],
            settings,
            tile_size: 8,
            priority: 0,
            width: 16,
            height: 16,
            frames: None,
        };
        let job = farm.create_job(new).await.unwrap();
        let (dialer, calls) = hemifarm_worker::inproc::channel();
        serve(farm.clone(), Budget::new(64 << 20), calls);
        (farm, secret, dialer, job)
    }

    fn hello(id: &str) -> WorkerMessage {
        let h = Hello { worker_id: id.into(), slots: 1, version: "test".into(), ..Hello::default() };
        WorkerMessage { msg: Some(worker_message::Msg::Hello(h)) }
    }

    /// The coordinator's messages to one session, and those received but not yet taken (an
    /// assignment may come before the acknowledgement of the tile before it).
    struct Inbox(UnboundedReceiver<CoordinatorMessage>, Vec<coordinator_message::Msg>);

    impl Inbox {
        /// The first message `f` picks, within 10 s; the others stay for later.
        async fn take<T>(&mut self, f: impl Fn(&coordinator_message::Msg) -> Option<T>) -> T {
            let pick = async {
                loop {
                    if let Some((i, v)) = self.1.iter().enumerate().find_map(|(i, m)| f(m).map(|v| (i, v))) {
                        self.1.remove(i);
                        return v;
                    }
                    let m = self.0.recv().await.expect("the session ended");
                    self.1.extend(m.msg);
                }
            };
            tokio::time::timeout(Duration::from_secs(10), pick).await.expect("no such message within 10 s")
        }
        async fn assignment(&mut self) -> Assignment {
            self.take(|m| if let coordinator_message::Msg::Assignment(a) = m { Some(a.clone()) } else { None }).await
        }
        async fn ack(&mut self) -> hemifarm_proto::v1::Ack {
            self.take(|m| if let coordinator_message::Msg::Ack(k) = m { Some(k.clone()) } else { None }).await
        }
    }

    /// The assignment rendered for real, as the worker renders it.
    fn render(a: &Assignment) -> hemifarm_proto::v1::TileResult {
        let settings: RenderSettings = serde_json::from_str(&a.settings_json).unwrap();
        let scene = Scene::from_gltf_slice_frame(TINY, None, &Default::default(), Default::default()).unwrap();
        let out = hemifarm_render::passes::render_tile_pass(&scene, &settings, a.rect.unwrap().into(), a.pass);
        let mut r = hemifarm_worker::service::tile_result(a.attempt_id, &a.job_id, a.tile_index, &out, 0.0);
        (r.frame, r.pass) = (a.frame, a.pass);
        r
    }

    async fn send_result(tx: &mpsc::Sender<WorkerMessage>, r: &hemifarm_proto::v1::TileResult) {
        for m in hemifarm_proto::result_messages(r) {
            tx.send(m).await.unwrap();
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn only_the_local_secret_is_admitted_and_scenes_come_whole() {
        let dir = tempfile::tempdir().unwrap();
        let (farm, secret, dialer, _) = farm(dir.path()).await;
        for token in [None, Some("api-token"), Some("local-0000")] {
            let (_tx, rx) = mpsc::channel(4);
            let e = dialer.work(token.map(String::from), rx).await.unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "{token:?}: {e}");
            let e = dialer.stream_scene(token.map(String::from), "00").await.err().unwrap();
            assert_eq!(e.code(), Code::Unauthenticated, "{token:?}: {e}");
        }
        assert_eq!(farm.metrics.worker_sessions_refused.get(), 6, "every refusal is counted, as over gRPC");
        let hash = hemifarm_worker::scene_fetch::fetch(
            &hemifarm_worker::link::Link::InProcess { dialer: dialer.clone(), token: Some(secret.clone()) },
            &farm.store.put_scene(TINY).unwrap(),
        )
        .await
        .unwrap();
        assert_eq!(hash, TINY, "the scene's bytes, sha256-checked by the worker's own fetch");
        let e = dialer.stream_scene(Some(secret), "not-a-hash").await.err().unwrap();
        assert_eq!(e.code(), Code::InvalidArgument, "{e}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn an_impossible_tile_is_refused_and_a_true_one_acknowledged_as_over_grpc() {
        let dir = tempfile::tempdir().unwrap();
        let (farm, secret, dialer, job) = farm(dir.path()).await;
        let (tx, rx) = mpsc::channel(64);
        tx.send(hello("local-test")).await.unwrap();
        let mut inbox = Inbox(dialer.work(Some(secret.clone()), rx).await.unwrap(), vec![]);
        let first = inbox.assignment().await;
        // A NaN in the first pixel: the same PixelCheck as a remote tile's, the same failed attempt.
        let good = render(&first);
        let mut pixels = good.pixels.to_vec();
        pixels[..4].copy_from_slice(&f32::NAN.to_le_bytes());
        send_result(&tx, &hemifarm_proto::v1::TileResult { pixels: pixels.into(), ..good.clone() }).await;
        let mut a = inbox.assignment().await;
        let status = farm.sched.job_status(&job).unwrap();
        assert_eq!(status.attempts.retries, 1, "the NaN tile was not a failed attempt: {status:?}");
        // Every tile rendered for real is stored and acknowledged, the refused one included.
        let total = farm.sched.job_status(&job).unwrap().tiles.total;
        for i in 1..=total {
            send_result(&tx, &render(&a)).await;
            let ack = inbox.ack().await;
            assert_eq!((ack.attempt_id, ack.accepted), (a.attempt_id, true), "{}", ack.reason);
            if i < total {
                a = inbox.assignment().await;
            }
        }
        let status = farm.sched.job_status(&job).unwrap();
        assert_eq!(status.tiles.done, total, "{status:?}");

        // A chunk with no result before it ends the session, counted as malformed.
        let malformed = farm.metrics.worker_messages_malformed.get();
        let (tx, rx) = mpsc::channel(8);
        tx.send(hello("local-test-2")).await.unwrap();
        let mut inbound = dialer.work(Some(secret), rx).await.unwrap();
        let chunk = TileChunk { attempt_id: 7, data: vec![0u8; 16].into() };
        tx.send(WorkerMessage { msg: Some(worker_message::Msg::Chunk(chunk)) }).await.unwrap();
        let ended = tokio::time::timeout(Duration::from_secs(10), async { while inbound.recv().await.is_some() {} }).await;
        assert!(ended.is_ok(), "the session outlived a stray chunk");
        assert_eq!(farm.metrics.worker_messages_malformed.get(), malformed + 1);
    }
}
