//! The odometry node: images (and CameraInfo) in, nav_msgs/Odometry and /tf out, fed through
//! an [`Odometry`] stream. A receiving thread keeps only the newest image while the GPU is
//! busy, counting the ones it replaces as dropped; the stream pairs consecutive processed
//! frames, so a motion always spans two frames that were both processed.

use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rustdds::{DataReaderStatus, DataWriterStatus, StatusEvented};

use super::dds::{qos, Bus, Cdr};
use super::OdometryTrack;
use crate::engine::{Engine, Odometry};
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Motion};
use crate::io::bag::odometry::{odometry_message, tf_message, OdometryFrame};
use crate::io::bag::{image_message, parse_camera_info, ImageType};
use crate::io::image::Image;
use crate::io::outputs::FrameRecord;
use crate::io::sequence::BagMessage;
use crate::io::write_atomic;
use crate::run::Results;

/// What the node subscribes to and publishes, and where.
#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// The DDS domain (ROS_DOMAIN_ID).
    pub domain_id: u16,
    /// The interfaces DDS may use (empty: all).
    pub networks: Vec<IpAddr>,
    /// sensor_msgs/Image, or sensor_msgs/CompressedImage where the name ends in /compressed.
    pub image_topic: String,
    /// sensor_msgs/CameraInfo; None when the camera is given.
    pub camera_info_topic: Option<String>,
    /// The camera when it is given (`--calib`, `--intrinsics`), with the image size it was
    /// calibrated at where known.
    pub camera: Option<(Intrinsics, Option<(u32, u32)>)>,
    pub odom_topic: String,
    /// The odometry's frame (header.frame_id), `odom` by default.
    pub frame_id: String,
    /// The camera's frame (child_frame_id); None: each image's header.frame_id.
    pub child_frame_id: Option<String>,
    /// Also publish odom -> camera on /tf.
    pub tf: bool,
    /// Seconds between status lines.
    pub status_every: Duration,
    /// Where to write the files of `posefm run` for the frames processed, at the end.
    pub record: Option<PathBuf>,
}

/// What the node did: frames received, processed, dropped while the GPU was busy, and skipped
/// as bad; the latency from each published frame's stamp to its publication.
#[derive(Clone, Debug, Default)]
pub struct NodeStats {
    pub received: u64,
    pub processed: u64,
    pub dropped: u64,
    pub skipped: u64,
    pub latencies_ms: Vec<f64>,
}

impl NodeStats {
    /// "processed 12, dropped 3, skipped 0 of 15 frames; latency median 85 ms, p95 120 ms".
    pub fn line(&self) -> String {
        let mut l = self.latencies_ms.clone();
        l.sort_by(f64::total_cmp);
        let at = |q: f64| {
            l.get(((l.len() as f64 - 1.0) * q).round() as usize)
                .copied()
        };
        let latency = match (at(0.5), at(0.95)) {
            // Stamps a minute or more from now are not wall-clock time (a simulator's clock, a
            // bag replayed with its own stamps): a latency cannot be told from them.
            (Some(m), _) if m.abs() >= STAMPS_NOT_WALL_CLOCK_MS => {
                "latency unknown: the image stamps are not wall-clock time".into()
            }
            (Some(m), Some(p)) => format!("latency median {m:.0} ms, p95 {p:.0} ms"),
            _ => "no latency yet".into(),
        };
        format!(
            "processed {}, dropped {}, skipped {} of {} frames; {latency}",
            self.processed, self.dropped, self.skipped, self.received
        )
    }
}

/// A median "latency" this large (ms, either way) means the stamps are on another clock.
const STAMPS_NOT_WALL_CLOCK_MS: f64 = 60_000.0;

/// The newest message of a topic, and how many arrived since the last take.
#[derive(Default)]
struct Latest {
    message: Option<Cdr>,
    arrived: u64,
}

/// The receiving thread and the newest image and CameraInfo it has kept.
struct Receiver {
    images: Arc<Mutex<Latest>>,
    infos: Arc<Mutex<Latest>>,
    /// Publishers that cannot connect, and why.
    warnings: Arc<Mutex<Vec<String>>>,
    thread: std::thread::JoinHandle<()>,
}

/// Receives on a thread of its own until `stop`: the newest image and CameraInfo are kept.
fn receive(
    bus: &Bus,
    config: &NodeConfig,
    image_type: &str,
    stop: Arc<AtomicBool>,
) -> Result<Receiver> {
    let mut images = bus.reader(&config.image_topic, image_type, qos::sensor_data(5))?;
    let mut infos = match &config.camera_info_topic {
        Some(t) => Some(bus.reader(t, "sensor_msgs/CameraInfo", qos::sensor_data(5))?),
        None => None,
    };
    let (image, info) = (
        Arc::<Mutex<Latest>>::default(),
        Arc::<Mutex<Latest>>::default(),
    );
    let (image_slot, info_slot) = (image.clone(), info.clone());
    let warnings = Arc::<Mutex<Vec<String>>>::default();
    let told = warnings.clone();
    let names = (
        config.image_topic.clone(),
        config.camera_info_topic.clone().unwrap_or_default(),
    );
    let thread = std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let mut idle = true;
            while let Some(status) = images.try_recv_status() {
                lock(&told).extend(incompatible_publisher(&names.0, status));
            }
            while let Some(status) = infos.as_ref().and_then(|i| i.try_recv_status()) {
                lock(&told).extend(incompatible_publisher(&names.1, status));
            }
            while let Ok(Some(sample)) = images.take_next_sample() {
                let mut slot = lock(&image_slot);
                slot.message = Some(sample.into_value());
                slot.arrived += 1;
                idle = false;
            }
            if let Some(infos) = infos.as_mut() {
                while let Ok(Some(sample)) = infos.take_next_sample() {
                    lock(&info_slot).message = Some(sample.into_value());
                    idle = false;
                }
            }
            if idle {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    });
    Ok(Receiver {
        images: image,
        infos: info,
        warnings,
        thread,
    })
}

/// A publisher whose QoS the node's sensor-data subscription cannot take (best effort,
/// volatile: any reliability and durability can feed it, so this is a deadline, liveliness or
/// ownership the publisher insists on).
fn incompatible_publisher(topic: &str, status: DataReaderStatus) -> Option<String> {
    match status {
        DataReaderStatus::RequestedIncompatibleQos { last_policy_id, .. } => Some(format!(
            "warning: a publisher on {topic} offers QoS that does not match the node's subscription (best effort, volatile, keep last 5) in its {last_policy_id:?} policy: it is not connected"
        )),
        _ => None,
    }
}

/// A subscriber that asks for more than the node offers (reliable, volatile).
fn incompatible_subscriber(topic: &str, status: DataWriterStatus) -> Option<String> {
    match status {
        DataWriterStatus::OfferedIncompatibleQos { last_policy_id, .. } => Some(format!(
            "warning: a subscriber of {topic} asks for QoS the node does not offer (reliable, volatile) in its {last_policy_id:?} policy: it gets nothing"
        )),
        _ => None,
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The camera of the next frame: given, from the latest CameraInfo, or none yet.
type Camera = std::result::Result<Option<(Intrinsics, Option<(u32, u32)>)>, String>;

/// A frame the node takes to the GPU.
struct Admitted {
    stamp: (i32, u32),
    frame_id: String,
    image: Image,
    camera: Intrinsics,
}

/// Why a message does not reach the GPU.
#[derive(Debug, PartialEq)]
enum Skip {
    /// No camera yet (no CameraInfo has come).
    NoCamera,
    /// A bad message: the warning, naming the topic and the stamp.
    Bad(String),
}

/// Checks an image message before the GPU sees it: that it parses and decodes, that the
/// camera is known and of its size (the camera's, else `size`, the stream's frames'), and that
/// its stamp is after `last`, the last processed frame's.
fn admit(
    topic: &str,
    kind: ImageType,
    bytes: &[u8],
    camera: Camera,
    size: Option<(u32, u32)>,
    last: Option<(i32, u32)>,
) -> std::result::Result<Admitted, Skip> {
    let (stamp, frame_id, image) = image_message(kind, bytes)
        .map_err(|e| Skip::Bad(format!("{topic} {}: {e}", stamp_text(bytes))))?;
    let at = format!("{topic} at {}.{:09}", stamp.0, stamp.1);
    let (camera, camera_size) = match camera {
        Ok(Some(c)) => c,
        Ok(None) => return Err(Skip::NoCamera),
        Err(e) => return Err(Skip::Bad(format!("{at}: the camera: {e}"))),
    };
    let size = camera_size.or(size).unwrap_or((image.width, image.height));
    if (image.width, image.height) != size {
        return Err(Skip::Bad(format!(
            "{at}: the image is {}x{}, the camera's are {}x{} (a size change without a new CameraInfo)",
            image.width, image.height, size.0, size.1
        )));
    }
    if let Some(last) = last.filter(|last| stamp <= *last) {
        return Err(Skip::Bad(format!(
            "{at}: the stamp is not after the last frame's ({}.{:09})",
            last.0, last.1
        )));
    }
    Ok(Admitted {
        stamp,
        frame_id,
        image,
        camera,
    })
}

/// Runs the node on `engine` until `stop` is set, telling warnings and status lines to `log`.
pub fn run(
    engine: Engine,
    config: &NodeConfig,
    stop: Arc<AtomicBool>,
    log: &mut dyn FnMut(&str),
) -> Result<NodeStats> {
    let compressed = config.image_topic.ends_with("/compressed");
    let (kind, image_type) = match compressed {
        true => (ImageType::Compressed, "sensor_msgs/CompressedImage"),
        false => (ImageType::Raw, "sensor_msgs/Image"),
    };
    let bus = Bus::open(config.domain_id, &config.networks)?;
    let odom = bus.writer(&config.odom_topic, "nav_msgs/Odometry", qos::reliable(10))?;
    let tf = match config.tf {
        true => Some(bus.writer("/tf", "tf2_msgs/TFMessage", qos::reliable(100))?),
        false => None,
    };
    let receiver = receive(&bus, config, image_type, stop.clone())?;
    let (images, infos) = (&receiver.images, &receiver.infos);
    let topic = config.image_topic.as_str();
    let mut stats = NodeStats::default();
    let mut stream = Stream::new(engine);
    let mut waiting_told = false;
    let mut status_at = Instant::now() + config.status_every;
    let result = loop {
        if stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        for warning in lock(&receiver.warnings).drain(..) {
            log(&warning);
        }
        while let Some(status) = odom.try_recv_status() {
            incompatible_subscriber(&config.odom_topic, status)
                .iter()
                .for_each(|w| log(w));
        }
        while let Some(status) = tf.as_ref().and_then(|tf| tf.try_recv_status()) {
            incompatible_subscriber("/tf", status)
                .iter()
                .for_each(|w| log(w));
        }
        if Instant::now() >= status_at {
            log(&format!("node: {}", stats.line()));
            status_at += config.status_every;
        }
        let (message, arrived) = {
            let mut slot = lock(images);
            (slot.message.take(), std::mem::take(&mut slot.arrived))
        };
        let Some(Cdr(bytes)) = message else {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        stats.received += arrived;
        stats.dropped += arrived - 1;
        let camera = match (&config.camera, lock(infos).message.as_ref()) {
            (Some((k, size)), _) => Ok(Some((*k, *size))),
            (None, Some(Cdr(info))) => parse_camera_info(info)
                .map(|(w, h, k)| Some((k, Some((w, h)))))
                .map_err(|e| format!("{}: {e}", config.camera_info_topic.as_deref().unwrap_or(""))),
            (None, None) => Ok(None),
        };
        let frame = match admit(topic, kind, &bytes, camera, stream.size, stream.last_stamp) {
            Ok(frame) => frame,
            Err(skip) => {
                stats.skipped += 1;
                match skip {
                    Skip::Bad(why) => log(&format!("warning: {why}; skipped")),
                    Skip::NoCamera if !waiting_told => {
                        waiting_told = true;
                        log(&format!(
                            "node: waiting for a CameraInfo on {}",
                            config.camera_info_topic.as_deref().unwrap_or("")
                        ));
                    }
                    Skip::NoCamera => {}
                }
                continue;
            }
        };
        let odometry = match stream.push(&frame) {
            Ok(o) => o,
            Err(e) => break Err(e),
        };
        stats.processed += 1;
        let child = config.child_frame_id.as_deref().unwrap_or(&frame.frame_id);
        let published = odom
            .write(
                Cdr(odometry_message(&odometry, &config.frame_id, child)),
                None,
            )
            .map_err(|e| Error::Invalid(format!("cannot publish on {}: {e}", config.odom_topic)))
            .and_then(|_| match &tf {
                Some(tf) => tf
                    .write(Cdr(tf_message(&odometry, &config.frame_id, child)), None)
                    .map_err(|e| Error::Invalid(format!("cannot publish on /tf: {e}"))),
                None => Ok(()),
            });
        if let Err(e) = published {
            break Err(e);
        }
        stats.latencies_ms.push(since_ms(frame.stamp));
    };
    stop.store(true, Ordering::Relaxed);
    let _ = receiver.thread.join();
    log(&format!("node: {}", stats.line()));
    let recorded = match &config.record {
        Some(dir) => stream.record(dir, topic).map(|files| {
            let names: Vec<String> = (files.iter())
                .filter_map(|f| f.file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .collect();
            match names.is_empty() {
                true => log("node: --record: no frame was processed, nothing written"),
                false => log(&format!(
                    "node: wrote into {}: {}",
                    dir.display(),
                    names.join(", ")
                )),
            }
        }),
        None => Ok(()),
    };
    result.and(recorded).map(|_| stats)
}

/// The stream the node feeds: its odometry (made at the first frame, with its camera), the
/// poses so far, and what `--record` writes.
struct Stream {
    engine: Option<Engine>,
    odometry: Option<(Odometry, Intrinsics)>,
    track: OdometryTrack,
    last_stamp: Option<(i32, u32)>,
    /// The size of the stream's frames.
    size: Option<(u32, u32)>,
    /// Per processed frame its time and message; per pair its motion.
    times: Vec<f64>,
    stamps: Vec<(i32, u32)>,
    motions: Vec<Motion>,
}

impl Stream {
    fn new(engine: Engine) -> Self {
        Stream {
            engine: Some(engine),
            odometry: None,
            track: OdometryTrack::default(),
            last_stamp: None,
            size: None,
            times: Vec::new(),
            stamps: Vec::new(),
            motions: Vec::new(),
        }
    }

    /// Pushes a frame; a new camera starts the stream again from this frame.
    fn push(&mut self, frame: &Admitted) -> Result<OdometryFrame> {
        let (stamp, k) = (frame.stamp, frame.camera);
        let time = stamp.0 as f64 + stamp.1 as f64 * 1e-9;
        let odometry = match self.odometry.take() {
            Some((odometry, current)) if current == k => odometry,
            previous => {
                // The first frame, or a new camera: the stream starts again from this frame.
                if let Some((odometry, _)) = previous {
                    *self = Stream::new(odometry.into_engine());
                }
                self.engine
                    .take()
                    .ok_or_else(|| Error::Invalid("the engine is gone".into()))?
                    .odometry(k)
            }
        };
        let odometry = &mut self.odometry.insert((odometry, k)).0;
        let motion = odometry.push(&frame.image)?;
        self.last_stamp = Some(stamp);
        self.size = Some((frame.image.width, frame.image.height));
        self.times.push(time);
        self.stamps.push(stamp);
        Ok(match motion {
            None => self.track.first(stamp, time),
            Some(motion) => {
                let odometry = self.track.step(&motion, stamp, time);
                self.motions.push(motion);
                odometry
            }
        })
    }

    /// `--record DIR`: the files of `posefm run` and its odometry bag, for the frames processed
    /// since the camera last changed.
    fn record(&self, dir: &Path, topic: &str) -> Result<Vec<PathBuf>> {
        if self.times.is_empty() {
            return Ok(Vec::new());
        }
        let frames = self
            .stamps
            .iter()
            .enumerate()
            .map(|(index, stamp)| FrameRecord {
                index,
                path: PathBuf::new(),
                message: Some(BagMessage {
                    topic: topic.to_string(),
                    channel: 0,
                    index,
                    stamp: *stamp,
                    header: Ok(self.size.unwrap_or_default()),
                }),
            })
            .collect();
        let results = Results::from_parts(
            "node".into(),
            self.times.clone(),
            self.motions.clone(),
            None,
        )?
        .with_frames(frames)?;
        let mut files = results.write(dir)?;
        let bag = dir.join("odometry.mcap");
        write_atomic(&bag, &results.odometry_mcap()?)?;
        files.push(bag);
        Ok(files)
    }
}

/// Milliseconds from a stamp to now (the sender's clock and ours: one host, or synchronised).
fn since_ms(stamp: (i32, u32)) -> f64 {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    (now.as_secs_f64() - (stamp.0 as f64 + stamp.1 as f64 * 1e-9)) * 1e3
}

/// A message's stamp where its header reads, for a warning about the rest of it.
fn stamp_text(bytes: &[u8]) -> String {
    let mut r = match crate::io::bag::cdr::CdrReader::new(bytes) {
        Ok(r) => r,
        Err(_) => return "a message without a CDR header".into(),
    };
    match (r.i32("sec"), r.u32("nanosec")) {
        (Ok(s), Ok(n)) => format!("at {s}.{n:09}"),
        _ => "a message too short for a stamp".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::bag::cdr::CdrWriter;

    #[test]
    fn the_status_line_tells_stamps_on_another_clock() {
        let stats = |latencies_ms: Vec<f64>| NodeStats {
            received: 3,
            processed: 3,
            latencies_ms,
            ..NodeStats::default()
        };
        assert_eq!(
            stats(vec![80.0, 85.0, 120.0]).line(),
            "processed 3, dropped 0, skipped 0 of 3 frames; latency median 85 ms, p95 120 ms"
        );
        // Stamps from a simulator's clock that started at 0.
        let line = stats(vec![1.798e12; 3]).line();
        assert!(
            line.ends_with("latency unknown: the image stamps are not wall-clock time"),
            "{line}"
        );
        assert!(stats(vec![-9e5; 3]).line().contains("latency unknown"));
    }

    fn image(stamp: (i32, u32), encoding: &str, w: u32, h: u32) -> Vec<u8> {
        let mut c = CdrWriter::new();
        c.i32(stamp.0);
        c.u32(stamp.1);
        c.string("camera");
        c.u32(h);
        c.u32(w);
        c.string(encoding);
        c.u8(0);
        c.u32(3 * w);
        c.bytes(&vec![90; (3 * w * h) as usize]);
        c.finish()
    }

    /// Every bad message is skipped with a warning naming the topic, the stamp and why.
    #[test]
    fn bad_messages_are_told_and_skipped() {
        let k = Intrinsics::new(60.0, 60.0, 32.0, 24.0).unwrap();
        let camera = || Ok(Some((k, Some((64, 48)))));
        let good = image((10, 5), "rgb8", 64, 48);
        let mut truncated = good.clone();
        truncated.truncate(40);
        let stream = (Some((64, 48)), Some((10, 0)));
        let rows: [(&str, Vec<u8>, Camera, &[&str]); 6] = [
            ("wrong encoding", image((10, 5), "yuv422", 64, 48), camera(), &["at 10.000000005", "encoding 'yuv422' is not supported"]),
            ("size change", image((10, 5), "rgb8", 32, 24), camera(), &["at 10.000000005", "the image is 32x24, the camera's are 64x48 (a size change without a new CameraInfo)"]),
            ("stamp backwards", image((9, 0), "rgb8", 64, 48), camera(), &["at 9.000000000", "not after the last frame's (10.000000000)"]),
            ("same stamp", image((10, 0), "rgb8", 64, 48), camera(), &["at 10.000000000", "not after the last frame's"]),
            ("empty image", image((10, 5), "rgb8", 0, 0), camera(), &["at 10.000000005", "has no pixels"]),
            ("truncated CDR", truncated, camera(), &["at 10.000000005"]),
        ];
        for (row, bytes, camera, needles) in rows {
            match admit(
                "/cam/image_raw",
                ImageType::Raw,
                &bytes,
                camera,
                stream.0,
                stream.1,
            ) {
                Err(Skip::Bad(why)) => {
                    assert!(why.starts_with("/cam/image_raw "), "{row}: {why}");
                    for n in needles {
                        assert!(why.contains(n), "{row}: {n:?} in {why}");
                    }
                }
                Err(other) => panic!("{row}: {other:?}"),
                Ok(_) => panic!("{row}: admitted"),
            }
        }
        let admitted = admit(
            "/cam/image_raw",
            ImageType::Raw,
            &good,
            camera(),
            stream.0,
            stream.1,
        )
        .unwrap();
        assert_eq!(
            (admitted.stamp, admitted.frame_id.as_str()),
            ((10, 5), "camera")
        );
        assert!(matches!(
            admit(
                "/cam/image_raw",
                ImageType::Raw,
                &good,
                Ok(None),
                stream.0,
                stream.1
            ),
            Err(Skip::NoCamera)
        ));
    }
}
