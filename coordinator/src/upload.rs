//! A tile result's pixels arriving on a `Work` stream (gRPC or in-process, [`crate::work_session`]): the result (its header: `pixel_bytes`
//! set, `pixels` empty) and then exactly that many bytes in `TileChunk`s of at most
//! [`hemifarm_proto::TILE_CHUNK_BYTES`], so no message, and no receive buffer, outgrows a chunk
//! (tonic keeps a stream's buffer at its largest message's size).
//!
//! The whole tile's bytes are reserved from the farm's result budget ([`crate::inflight`]) when
//! its header arrives, before any chunk is read: a worker whose tile does not fit waits unread
//! (HTTP/2 flow control holds it), and the chunks are paid from the reservation
//! ([`Held::prepay`]) so a half-received tile never waits for budget another holds. Each chunk
//! is checked as it arrives (size, order, and every value: [`PixelCheck`]); after the first
//! impossible value the rest is read and dropped, and the attempt fails. Anything else on the
//! stream before the tile is complete cannot be told apart from a lie, and ends the stream.

use crate::inflight::{Budget, GRACE, Held, MIN_RATE, Permit};
use crate::scheduler::PixelCheck;
use futures::{Stream, StreamExt};
use hemifarm_proto::v1::{TileResult, WorkerMessage, worker_message};
use hemifarm_proto::{MAX_TILE_BYTES, TILE_CHUNK_BYTES};
use std::time::Duration;
use tonic::Status;

/// Where a session's messages come from, as received, or why the stream failed: tonic's
/// `Streaming` for a remote worker, a channel for the embedded one (`crate::inproc`).
pub trait Inbound: Stream<Item = Result<WorkerMessage, Status>> + Unpin + Send + 'static {}
impl<S: Stream<Item = Result<WorkerMessage, Status>> + Unpin + Send + 'static> Inbound for S {}

/// What became of a tile's pixels.
pub enum Received {
    /// All there and possible: the result with its pixels, and its share of the budget.
    Tile(TileResult, Option<Permit>),
    /// All there, and a value no renderer makes: the attempt fails with this reason.
    Impossible { attempt: u64, why: String },
}

/// Why the stream must end.
#[derive(Debug, thiserror::Error)]
pub enum UploadError {
    #[error("result for attempt {attempt} announces {bytes} bytes of pixels, more than a tile may hold ({max})")]
    TooLarge { attempt: u64, bytes: u64, max: usize },
    #[error("result for attempt {0} carries its pixels inline: they must follow it as TileChunk messages")]
    Inline(u64),
    #[error("attempt {attempt}: {what} while {left} bytes of its pixels were still to come")]
    Broken { attempt: u64, left: u64, what: String },
}

/// Bytes of framing a tile's chunks may add to its pixels (a few per chunk; generous).
fn framing(bytes: u64) -> u64 {
    bytes.div_ceil(TILE_CHUNK_BYTES as u64) * 64 + 64 * 1024
}

/// Reads the pixels `header` announces from `inbound` (a gRPC stream or the in-process
/// channel: the same checks), under a reservation of `budget`.
pub async fn receive(mut header: TileResult, inbound: &mut impl Inbound, held: &Held, budget: &Budget) -> Result<Received, UploadError> {
    let (attempt, n) = (header.attempt_id, header.pixel_bytes);
    if !header.pixels.is_empty() {
        return Err(UploadError::Inline(attempt));
    }
    if n > MAX_TILE_BYTES as u64 {
        return Err(UploadError::TooLarge { attempt, bytes: n, max: MAX_TILE_BYTES });
    }
    let reservation = budget.reserve((n + framing(n)) as usize).await;
    held.prepay((n + framing(n)) as usize);
    let deadline = tokio::time::Instant::now() + GRACE + Duration::from_secs_f64(n as f64 / MIN_RATE as f64);
    let area = header.rect.map_or(0, |q| q.w as usize * q.h as usize);
    let check = PixelCheck::new(&header.channels, area);
    let mut pixels = Some(Vec::with_capacity(n as usize));
    let mut why = None;
    let mut got = 0u64;
    let broken = |left: u64, what: String| UploadError::Broken { attempt, left, what };
    while got < n {
        let m = match tokio::time::timeout_at(deadline, inbound.next()).await {
            Err(_) => return Err(broken(n - got, format!("not complete within {GRACE:?} plus 1 s per MiB"))),
            Ok(Some(Err(status))) => {
                return Err(broken(n - got, format!("the stream failed: {}", crate::logsafe::Short(status.message()))));
            }
            Ok(None) => return Err(broken(n - got, "the stream ended".into())),
            Ok(Some(Ok(m))) => m,
        };
        held.release_one();
        let Some(worker_message::Msg::Chunk(c)) = m.msg else {
            return Err(broken(n - got, "another message came".into()));
        };
        let len = c.data.len() as u64;
        if c.attempt_id != attempt || len == 0 || len > TILE_CHUNK_BYTES as u64 || len % 4 != 0 || got + len > n {
            let what = format!("a chunk of {len} bytes for attempt {} came (at most {TILE_CHUNK_BYTES}, whole f32s)", c.attempt_id);
            return Err(broken(n - got, what));
        }
        if why.is_none() {
            if let Err(e) = check.feed(got as usize, &c.data) {
                // Read on to the tile's end (to stay in step), keeping none of it.
                why = Some(e);
                pixels = None;
            }
        }
        if let Some(p) = &mut pixels {
            p.extend_from_slice(&c.data);
        }
        got += len;
    }
    held.prepay(0);
    if let Some(why) = why {
        return Ok(Received::Impossible { attempt, why });
    }
    header.pixels = pixels.unwrap_or_default().into();
    Ok(Received::Tile(header, reservation))
}
