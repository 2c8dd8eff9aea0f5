//! A farm-wide budget of worker message bytes in flight: backpressure, not buffering.
//!
//! Each `Work` stream's request body is read through [`BudgetedBody`], which parses the gRPC
//! framing as it passes (a 5-byte prefix: a compression flag and the message's length, then
//! the message) and, at each message's prefix, waits for that many bytes of the farm's
//! [`Budget`] (a tokio `Semaphore` in KiB permits) before it lets the message's bytes through.
//! While it waits it does not read the stream, so HTTP/2 flow control stops the worker. Messages
//! are at most 4 MiB since results travel in chunks, so what holds a large tile back is the
//! whole-tile reservation its header makes (below, `crate::upload`); the 4 × 212 MB memory
//! figure in docs/RELIABILITY.md §9 (`trust_bench -- memory`) measures the two together.
//!
//! The permit is held until the session's handler is done with the message ([`Held::take_one`],
//! one per message, oldest first) or the stream ends. A tile's pixels come as chunks after its
//! header (`crate::upload`): the handler reserves the whole tile's bytes at the header
//! ([`Budget::reserve`]) and its chunks pass on that reservation ([`Held::prepay`]), which goes
//! on to the scheduler and is held until the tile is durable (until then the store holds its
//! pixels). A stream that holds a permit must finish
//! its message at [`MIN_RATE`] (after a grace of [`GRACE`]), or it is cut, so no worker can sit on
//! the budget by announcing a large message and trickling it.

use bytes::Bytes;
use http_body::{Body, Frame, SizeHint};
use std::collections::VecDeque;
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, ready};
use std::time::Duration;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Bytes per permit.
const UNIT: usize = 1024;
/// `serve --result-budget-mb` by default: one message at the message limit.
pub const DEFAULT_BUDGET_MB: usize = hemifarm_proto::MAX_MESSAGE_BYTES >> 20;
/// The slowest a worker may send a message it holds budget for.
pub const MIN_RATE: usize = 1 << 20;
/// Time allowed on top of the size at [`MIN_RATE`].
pub const GRACE: Duration = Duration::from_secs(10);

/// The farm's bytes in flight.
#[derive(Clone, Debug)]
pub struct Budget {
    sem: Arc<Semaphore>,
    units: u32,
}

impl Budget {
    pub fn new(bytes: usize) -> Budget {
        let units = (bytes / UNIT).clamp(1, Semaphore::MAX_PERMITS.min(u32::MAX as usize)) as u32;
        Budget { sem: Arc::new(Semaphore::new(units as usize)), units }
    }
    /// The budget's bytes not held by any message now.
    pub fn available_bytes(&self) -> usize {
        self.sem.available_permits() * UNIT
    }
    /// Waits for `bytes` of the budget (the whole budget if more): a tile's pixels, from its
    /// header until they are durable (`crate::upload`).
    pub async fn reserve(&self, bytes: usize) -> Option<Permit> {
        self.sem.clone().acquire_many_owned(self.units_for(bytes)).await.ok()
    }
    fn units_for(&self, len: usize) -> u32 {
        len.div_ceil(UNIT).clamp(1, self.units as usize) as u32
    }
}

/// The permits of one stream's messages, oldest first, and the bytes of its next messages
/// already paid for by a reservation.
#[derive(Clone, Debug, Default)]
pub struct Held(Arc<Mutex<Stream>>);

#[derive(Debug, Default)]
struct Stream {
    permits: VecDeque<OwnedSemaphorePermit>,
    prepaid: usize,
}

impl Held {
    fn lock(&self) -> std::sync::MutexGuard<'_, Stream> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
    /// The oldest message's permit: dropping it gives its bytes back to the budget.
    pub fn take_one(&self) -> Option<Permit> {
        self.lock().permits.pop_front()
    }
    /// The handler is done with the oldest message.
    pub fn release_one(&self) {
        drop(self.take_one());
    }
    /// The stream's next `bytes` of messages are paid for (a tile's reservation holds them), so
    /// they pass without taking budget of their own; 0 ends that.
    pub fn prepay(&self, bytes: usize) {
        self.lock().prepaid = bytes;
    }
    /// Takes `len` bytes of the prepaid ones, if there are as many.
    fn use_prepaid(&self, len: usize) -> bool {
        let mut s = self.lock();
        let paid = s.prepaid >= len;
        if paid {
            s.prepaid -= len;
        }
        paid
    }
    fn push(&self, p: OwnedSemaphorePermit) {
        self.lock().permits.push_back(p);
    }
}

/// One message's share of the budget, given back when dropped.
pub type Permit = OwnedSemaphorePermit;

type Acquire = Pin<Box<dyn Future<Output = Option<OwnedSemaphorePermit>> + Send>>;

/// A request body that takes budget for each message before passing its bytes on.
pub struct BudgetedBody<B> {
    inner: B,
    budget: Budget,
    held: Held,
    header: [u8; 5],
    header_len: usize,
    /// Bytes of the current message still to pass.
    remaining: usize,
    /// Data read and not yet passed on (what follows a message prefix awaiting budget).
    pending: Option<Bytes>,
    acquiring: Option<Acquire>,
    /// When the message that holds budget must be complete.
    deadline: Option<Pin<Box<tokio::time::Sleep>>>,
    announced: usize,
}

impl<B> BudgetedBody<B> {
    pub fn new(inner: B, budget: Budget, held: Held) -> Self {
        BudgetedBody {
            inner,
            budget,
            held,
            header: [0; 5],
            header_len: 0,
            remaining: 0,
            pending: None,
            acquiring: None,
            deadline: None,
            announced: 0,
        }
    }

    /// Splits `data` into what may pass now and what must wait for the next message's budget.
    fn scan(&mut self, mut data: Bytes) -> (Bytes, Option<Bytes>) {
        let mut i = 0;
        while i < data.len() {
            if self.remaining > 0 {
                let n = self.remaining.min(data.len() - i);
                self.remaining -= n;
                i += n;
                if self.remaining == 0 {
                    self.deadline = None;
                }
                continue;
            }
            self.header[self.header_len] = data[i];
            self.header_len += 1;
            i += 1;
            if self.header_len == 5 {
                self.header_len = 0;
                let len = u32::from_be_bytes([self.header[1], self.header[2], self.header[3], self.header[4]]) as usize;
                self.remaining = len;
                self.announced = len;
                if len == 0 || self.held.use_prepaid(len) {
                    // An empty message is decoded from its prefix alone, before this body is
                    // polled again: its (empty) permit must be there already, in order. A
                    // prepaid one (a tile's chunk) holds nothing of its own either.
                    if let Ok(p) = self.budget.sem.clone().try_acquire_many_owned(0) {
                        self.held.push(p);
                    }
                    continue;
                }
                let sem = self.budget.sem.clone();
                let units = self.budget.units_for(len);
                self.acquiring = Some(Box::pin(async move { sem.acquire_many_owned(units).await.ok() }));
                let rest = data.split_off(i);
                return (data, (!rest.is_empty()).then_some(rest));
            }
        }
        (data, None)
    }
}

impl<B> Body for BudgetedBody<B>
where
    B: Body<Data = Bytes> + Unpin,
    B::Error: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    type Data = Bytes;
    type Error = Box<dyn std::error::Error + Send + Sync>;

    fn poll_frame(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        let this = self.get_mut();
        loop {
            if this.acquiring.is_some() && this.held.use_prepaid(this.announced) {
                // Paid for since its prefix was read (a tile's reservation, taken by the
                // handler after the header): it must not queue for budget behind another
                // stream's reservation, which may wait for this very tile.
                this.acquiring = None;
                if let Ok(p) = this.budget.sem.clone().try_acquire_many_owned(0) {
                    this.held.push(p);
                }
            }
            if let Some(acq) = &mut this.acquiring {
                let Some(permit) = ready!(acq.as_mut().poll(cx)) else {
                    return Poll::Ready(None);
                };
                this.held.push(permit);
                this.acquiring = None;
                if this.remaining > 0 {
                    let secs = GRACE.as_secs_f64() + this.remaining as f64 / MIN_RATE as f64;
                    this.deadline = Some(Box::pin(tokio::time::sleep(Duration::from_secs_f64(secs))));
                }
            }
            if let Some(data) = this.pending.take() {
                let (now, rest) = this.scan(data);
                this.pending = rest;
                if !now.is_empty() {
                    return Poll::Ready(Some(Ok(Frame::data(now))));
                }
                continue;
            }
            match Pin::new(&mut this.inner).poll_frame(cx) {
                Poll::Pending => {
                    if let Some(d) = &mut this.deadline {
                        if d.as_mut().poll(cx).is_ready() {
                            let e = format!(
                                "a message of {} bytes held the result budget and was not complete within {:?} plus 1 s per MiB",
                                this.announced, GRACE
                            );
                            return Poll::Ready(Some(Err(e.into())));
                        }
                    }
                    return Poll::Pending;
                }
                Poll::Ready(None) => return Poll::Ready(None),
                Poll::Ready(Some(Err(e))) => return Poll::Ready(Some(Err(e.into()))),
                Poll::Ready(Some(Ok(frame))) => match frame.into_data() {
                    Ok(d) => this.pending = Some(d),
                    Err(frame) => return Poll::Ready(Some(Ok(frame))),
                },
            }
        }
    }

    fn is_end_stream(&self) -> bool {
        self.pending.is_none() && self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        SizeHint::default()
    }
}

/// The gRPC service with every `Work` stream's body read through the budget.
#[derive(Clone)]
pub struct Budgeted<S> {
    inner: S,
    budget: Budget,
}

impl<S> Budgeted<S> {
    pub fn new(inner: S, budget: Budget) -> Self {
        Budgeted { inner, budget }
    }
}

impl<S: tonic::server::NamedService> tonic::server::NamedService for Budgeted<S> {
    const NAME: &'static str = S::NAME;
}

impl<S> tower::Service<axum::http::Request<tonic::body::Body>> for Budgeted<S>
where
    S: tower::Service<axum::http::Request<tonic::body::Body>>,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = S::Future;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: axum::http::Request<tonic::body::Body>) -> Self::Future {
        if !req.uri().path().ends_with("/Work") {
            return self.inner.call(req);
        }
        let (mut parts, body) = req.into_parts();
        let held = Held::default();
        parts.extensions.insert(held.clone());
        parts.extensions.insert(self.budget.clone());
        let body = tonic::body::Body::new(BudgetedBody::new(body, self.budget.clone(), held));
        self.inner.call(axum::http::Request::from_parts(parts, body))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use http_body_util::BodyExt;

    fn framed(len: usize) -> Vec<u8> {
        let mut v = vec![0u8];
        v.extend((len as u32).to_be_bytes());
        v.extend(std::iter::repeat_n(7u8, len));
        v
    }

    #[tokio::test]
    async fn a_message_waits_for_budget_and_gives_it_back() {
        let budget = Budget::new(64 * 1024);
        // Two 48 KiB messages in one frame: the second cannot pass while the first holds budget.
        let mut data = framed(48 * 1024);
        data.extend(framed(48 * 1024));
        let inner = http_body_util::Full::new(Bytes::from(data));
        let held = Held::default();
        let mut body = BudgetedBody::new(inner, budget.clone(), held.clone());
        let mut got = 0;
        while got < 5 + 48 * 1024 {
            got += body.frame().await.unwrap().unwrap().into_data().unwrap().len();
        }
        assert_eq!(got, 5 + 48 * 1024 + 5, "the first message and the second's prefix pass");
        assert_eq!(budget.available_bytes(), 16 * 1024);
        let blocked = tokio::time::timeout(Duration::from_millis(50), body.frame()).await;
        assert!(blocked.is_err(), "the second message passed without budget");
        held.release_one();
        let second = body.frame().await.unwrap().unwrap().into_data().unwrap();
        assert_eq!(second.len(), 48 * 1024);
        assert_eq!(budget.available_bytes(), 16 * 1024);
        drop((body, held));
        assert_eq!(budget.available_bytes(), 64 * 1024, "a finished stream gives its budget back");
    }
}
