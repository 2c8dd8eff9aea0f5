//! A hostile worker for the e2e suite: it speaks the real protocol (`hemifarm-proto`'s tonic
//! client) and does what a bad host or a bad build might: results of the right shape holding
//! impossible values, messages about other sessions' attempts, leases held forever, floods.
//! Each [`Fake`] is one session; [`Fake::connect`] opens it on a runtime of its own, so the
//! tests stay blocking like the rest of the suite.

use hemifarm_proto::v1::coordinator_client::CoordinatorClient;
use hemifarm_proto::v1::{Assignment, CoordinatorMessage, Hello, TileResult, WorkerMessage, coordinator_message, worker_message};
use hemifarm_render::RenderSettings;
use hemifarm_render::tile::channel_names;
use std::time::Duration;
use tokio::sync::mpsc;
use tonic::Streaming;
use tonic::metadata::MetadataValue;

/// A tokio runtime for the fakes of one test.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap()
}

/// One session of a fake worker.
pub struct Fake {
    tx: mpsc::Sender<WorkerMessage>,
    rx: Streaming<CoordinatorMessage>,
}

/// The `Work` call's client with `token` (no message size limit of its own: a fake sends what it likes).
pub async fn client(
    url: &str,
    token: &str,
) -> CoordinatorClient<tonic::service::interceptor::InterceptedService<tonic::transport::Channel, impl tonic::service::Interceptor>> {
    let channel = tonic::transport::Endpoint::from_shared(url.to_string()).unwrap().connect().await.unwrap();
    let value: MetadataValue<_> = format!("Bearer {token}").parse().unwrap();
    CoordinatorClient::with_interceptor(channel, move |mut req: tonic::Request<()>| {
        req.metadata_mut().insert("authorization", value.clone());
        Ok(req)
    })
    .max_encoding_message_size(usize::MAX)
    .max_decoding_message_size(usize::MAX)
}

impl Fake {
    /// Opens a session as `worker_id` with `slots`; the coordinator's refusal as an error.
    pub async fn connect(url: &str, token: &str, worker_id: &str, slots: u32) -> Result<Fake, tonic::Status> {
        let mut c = client(url, token).await;
        let (tx, out) = mpsc::channel(1024);
        let hello = Hello { worker_id: worker_id.into(), slots, version: "fake".into(), hostname: "fake".into(), ..Default::default() };
        tx.send(WorkerMessage { msg: Some(worker_message::Msg::Hello(hello)) }).await.unwrap();
        let rx = c.work(tokio_stream::wrappers::ReceiverStream::new(out)).await?.into_inner();
        let mut f = Fake { tx, rx };
        // The welcome, or the refusal.
        f.rx.message().await?;
        Ok(f)
    }

    /// The next assignment within `wait`, skipping other messages.
    pub async fn assignment(&mut self, wait: Duration) -> Option<Assignment> {
        let deadline = tokio::time::Instant::now() + wait;
        loop {
            let m = tokio::time::timeout_at(deadline, self.rx.message()).await.ok()?.ok()??;
            if let Some(coordinator_message::Msg::Assignment(a)) = m.msg {
                return Some(a);
            }
        }
    }

    /// The next acknowledgement within `wait`, skipping other messages.
    pub async fn ack(&mut self, wait: Duration) -> Option<hemifarm_proto::v1::Ack> {
        let deadline = tokio::time::Instant::now() + wait;
        loop {
            let m = tokio::time::timeout_at(deadline, self.rx.message()).await.ok()?.ok()??;
            if let Some(coordinator_message::Msg::Ack(a)) = m.msg {
                return Some(a);
            }
        }
    }

    /// Sends a result as the real worker does: its header, then its pixels in chunks
    /// (`hemifarm_proto::result_messages`); false once the stream is gone.
    pub async fn send_result(&self, r: &TileResult) -> bool {
        for m in hemifarm_proto::result_messages(r) {
            if self.tx.send(m).await.is_err() {
                return false;
            }
        }
        true
    }

    /// Sends one message; false once the stream is gone.
    pub async fn send(&self, m: worker_message::Msg) -> bool {
        self.tx.send(WorkerMessage { msg: Some(m) }).await.is_ok()
    }

    /// Waits for the stream to end (the coordinator cut it) within `wait`; its status.
    pub async fn closed(&mut self, wait: Duration) -> Option<Result<(), tonic::Status>> {
        let deadline = tokio::time::Instant::now() + wait;
        loop {
            match tokio::time::timeout_at(deadline, self.rx.message()).await.ok()? {
                Ok(Some(_)) => continue,
                Ok(None) => return Some(Ok(())),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// A result of the right shape for `a` (its job's channels, its rectangle) with every value `v`.
pub fn result_filled(a: &Assignment, v: f32) -> TileResult {
    let settings: RenderSettings = serde_json::from_str(&a.settings_json).unwrap();
    let names: Vec<String> = channel_names(settings.method).iter().map(|s| s.to_string()).collect();
    let r = a.rect.unwrap();
    let n = (r.w * r.h) as usize * names.len();
    TileResult {
        attempt_id: a.attempt_id,
        job_id: a.job_id.clone(),
        tile_index: a.tile_index,
        rect: Some(r),
        pixels: v.to_le_bytes().repeat(n).into(),
        channels: names,
        stats_json: serde_json::to_string(&hemifarm_render::stats::RenderStats::default()).unwrap(),
        seconds: 0.01,
        frame: a.frame,
        pass: a.pass,
        pixel_bytes: 0,
    }
}
