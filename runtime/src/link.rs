//! A controller served over a byte link: what a sensor's firmware runs (`docs/sensor-link.md`).
//!
//! [`serve`] reads [`HostFrame`]s from a [`Transport`], loads the blob the host sends into the
//! caller's storage, checks it as [`Controller::from_blob_expecting`] does, and answers every
//! reset and reading with a [`SensorFrame`]. Every host frame gets exactly one answer, and a frame
//! that cannot be served (corrupt, out of order, before a blob) is answered with
//! [`SensorFrame::Error`] and changes nothing: the host always knows where the sensor stands, and
//! no input makes the sensor hang or panic.

use shared::link::{decode, encode, FrameError, FrameReader, HostFrame, LinkError, SensorFrame, MAX_WIRE_FRAME, PROTOCOL_VERSION, RESET_STEP};

use crate::{Controller, Expected, Reading};

/// A byte link to the host.
pub trait Transport {
    /// The next byte from the host, waiting for it; `None` once the link is closed (a firmware's
    /// link never closes).
    fn read_byte(&mut self) -> Option<u8>;
    /// Sends `bytes` to the host.
    fn write(&mut self, bytes: &[u8]);
}

/// What the host announced with [`HostFrame::Load`].
#[derive(Clone, Copy)]
struct Load {
    sensor: u32,
    fingerprint: u64,
    length: u32,
}

/// How serving one controller ended.
enum Next {
    /// The host starts loading another blob.
    Load(Load),
    /// The link closed.
    Closed,
}

/// Serves the host until the link closes, holding blobs of up to `storage.len()` bytes.
pub fn serve<T: Transport>(link: &mut T, storage: &mut [u8]) {
    let mut reader = FrameReader::default();
    let capacity = u32::try_from(storage.len()).unwrap_or(u32::MAX);
    send(link, &SensorFrame::Hello { nonce: 0, protocol: PROTOCOL_VERSION, capacity, sensor: None });
    let mut pending = None;
    loop {
        let Some((load, length)) = receive_blob(link, &mut reader, storage, capacity, pending.take()) else {
            return;
        };
        let expected = Expected { scenario_fingerprint: Some(load.fingerprint), sensor_id: Some(load.sensor) };
        let Some(blob) = storage.get(..length) else {
            send(link, &SensorFrame::Error(LinkError::BlobRefused));
            continue;
        };
        match Controller::from_blob_expecting(blob, expected) {
            Ok(controller) => {
                send(link, &SensorFrame::Loaded { sensor: controller.body().sensor_id, nodes: u16::from(controller.body().node_count) });
                match serve_controller(link, &mut reader, controller, capacity) {
                    Next::Load(next) => pending = Some(next),
                    Next::Closed => return,
                }
            }
            Err(_) => send(link, &SensorFrame::Error(LinkError::BlobRefused)),
        }
    }
}

fn send<T: Transport>(link: &mut T, frame: &SensorFrame) {
    let mut out = [0u8; MAX_WIRE_FRAME];
    if let Some(bytes) = encode(frame, &mut out).and_then(|n| out.get(..n)) {
        link.write(bytes);
    }
}

/// The next host frame's checked content, or `None` once the link closes. A byte sequence that is
/// not a frame is answered here and skipped.
fn next_frame<'r, T: Transport>(link: &mut T, reader: &'r mut FrameReader) -> Option<Result<HostFrame<'r>, FrameError>> {
    // Read until a frame ends; its content is then decoded from the reader's buffer.
    let ended = loop {
        let byte = link.read_byte()?;
        // The reader is borrowed again below: note only how the frame ended here.
        match reader.push(byte) {
            None => continue,
            Some(Ok(_)) => break Ok(()),
            Some(Err(e)) => break Err(e),
        }
    };
    Some(ended.and_then(|()| reader.last().ok_or(FrameError::Content).and_then(decode)))
}

fn refuse<T: Transport>(link: &mut T, e: FrameError) {
    let error = if e == FrameError::TooLong { LinkError::FrameTooLong } else { LinkError::BadFrame };
    send(link, &SensorFrame::Error(error));
}

/// Collects a blob's bytes into `storage`: the announced load and its length once complete.
fn receive_blob<T: Transport>(link: &mut T, reader: &mut FrameReader, storage: &mut [u8], capacity: u32, mut load: Option<Load>) -> Option<(Load, usize)> {
    let mut received: u32 = 0;
    load = load.and_then(|l| accept_load(link, l, capacity));
    loop {
        let frame = match next_frame(link, reader)? {
            Ok(f) => f,
            Err(e) => {
                refuse(link, e);
                continue;
            }
        };
        match frame {
            HostFrame::Hello { nonce } => send(link, &SensorFrame::Hello { nonce, protocol: PROTOCOL_VERSION, capacity, sensor: None }),
            HostFrame::Load { sensor, fingerprint, length } => {
                received = 0;
                load = accept_load(link, Load { sensor, fingerprint, length }, capacity);
            }
            HostFrame::Chunk { offset, bytes } => {
                let end = u32::try_from(bytes.len()).ok().and_then(|n| offset.checked_add(n));
                let slot = match (load, end) {
                    (Some(l), Some(end)) if offset == received && end <= l.length => storage.get_mut(offset as usize..end as usize).map(|slot| (slot, l, end)),
                    _ => None,
                };
                let Some((slot, l, end)) = slot else {
                    send(link, &SensorFrame::Error(LinkError::ChunkOutOfOrder { expected: received }));
                    continue;
                };
                slot.copy_from_slice(bytes);
                received = end;
                if end == l.length {
                    return Some((l, end as usize));
                }
                send(link, &SensorFrame::Stored { next: end });
            }
            HostFrame::Reset { .. } | HostFrame::Step { .. } => send(link, &SensorFrame::Error(LinkError::NoController)),
        }
    }
}

/// Answers a [`HostFrame::Load`]: the load if the blob fits (`Stored { next: 0 }`), else `None`
/// (`BlobTooLarge`).
fn accept_load<T: Transport>(link: &mut T, load: Load, capacity: u32) -> Option<Load> {
    if load.length > capacity {
        send(link, &SensorFrame::Error(LinkError::BlobTooLarge { length: load.length, capacity }));
        return None;
    }
    send(link, &SensorFrame::Stored { next: 0 });
    Some(load)
}

/// Answers resets and readings with `controller` until the host loads another blob.
fn serve_controller<T: Transport>(link: &mut T, reader: &mut FrameReader, mut controller: Controller<'_>, capacity: u32) -> Next {
    let sensor = controller.body().sensor_id;
    // The episode of the last reset and the step expected next (`None` before the first reset).
    let mut expected: Option<(u32, u32)> = None;
    loop {
        let frame = match next_frame(link, reader) {
            None => return Next::Closed,
            Some(Ok(f)) => f,
            Some(Err(e)) => {
                refuse(link, e);
                continue;
            }
        };
        let answer = match frame {
            HostFrame::Hello { nonce } => SensorFrame::Hello { nonce, protocol: PROTOCOL_VERSION, capacity, sensor: Some(sensor) },
            HostFrame::Load { sensor, fingerprint, length } => return Next::Load(Load { sensor, fingerprint, length }),
            HostFrame::Chunk { .. } => SensorFrame::Error(LinkError::ChunkOutOfOrder { expected: 0 }),
            HostFrame::Reset { episode, seed } => {
                let view = controller.reset(seed);
                expected = Some((episode, 0));
                SensorFrame::Action { episode, step: RESET_STEP, observation: 0, view: view.index() as u8 }
            }
            HostFrame::Step { episode, step, detected, range_mm, bearing_mrad } => match expected {
                Some((e, t)) if (e, t) == (episode, step) => {
                    // A refused reading leaves the controller as it was but uses up its step, as the
                    // controller called directly does: the host goes on with the next step.
                    expected = Some((e, t.saturating_add(1)));
                    match controller.step(Reading { detected, range_mm, bearing_mrad }) {
                        Ok(s) => SensorFrame::Action { episode, step, observation: s.observation.0, view: s.action.index() as u8 },
                        Err(_) => SensorFrame::Error(LinkError::Reading),
                    }
                }
                Some((episode, step)) => SensorFrame::Error(LinkError::OutOfOrder { episode, step }),
                None => SensorFrame::Error(LinkError::NoEpisode),
            },
        };
        send(link, &answer);
    }
}
