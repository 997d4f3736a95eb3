//! ROS 2 bags in MCAP: the image topics as a sequence (`posefm run --bag`), the camera from the
//! bag's sensor_msgs/CameraInfo, and `posefm bag-info`. Messages are read from start to end
//! with the `mcap` crate's linear reader (any chunk compression it knows), decoded from CDR by
//! [`super::bag_cdr`]; no ROS install is needed.
//!
//! A run reads the bag twice: once when the sequence is listed (every image message's header
//! and size, the camera info), once as the frames stream, decoding one message at a time.

use std::collections::BTreeMap;
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::bag_cdr::{CdrReader, CdrResult};
use crate::error::{Error, Result};
use crate::geometry::{Distortion, Intrinsics};
use crate::io::calib::CalibratedSize;
use crate::io::image::{decode_frame, Image};
use crate::io::sequence::{BagMessage, Frame, FrameRange, Sequence};

/// The two image message types, by their ROS 2 names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ImageType {
    Raw,
    Compressed,
}

/// What posefm reads from a channel: images or the camera, in CDR (ROS 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Content {
    Image(ImageType),
    CameraInfo,
}

impl Content {
    fn of(schema: &str, encoding: &str) -> Option<Self> {
        if encoding != "cdr" {
            return None;
        }
        match normalised_type(schema).as_str() {
            "sensor_msgs/msg/Image" => Some(Content::Image(ImageType::Raw)),
            "sensor_msgs/msg/CompressedImage" => Some(Content::Image(ImageType::Compressed)),
            "sensor_msgs/msg/CameraInfo" => Some(Content::CameraInfo),
            _ => None,
        }
    }

    fn is_image(this: Option<Self>) -> bool {
        matches!(this, Some(Content::Image(_)))
    }
}

/// `pkg/Name` (ROS 1 style) as `pkg/msg/Name`, the form rosbag2 writes.
fn normalised_type(schema: &str) -> String {
    match schema.split('/').collect::<Vec<_>>()[..] {
        [pkg, name] => format!("{pkg}/msg/{name}"),
        _ => schema.to_string(),
    }
}

/// A channel of the bag: its topic, message type (schema name) and encoding, and what of it
/// posefm reads (decided once, when the channel record is read).
#[derive(Clone, Debug)]
struct Channel {
    topic: String,
    schema: String,
    encoding: String,
    content: Option<Content>,
}

/// The messages of a bag file in file order, decompressed and owned.
struct Messages {
    file: std::fs::File,
    reader: LinearReader,
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, Channel>,
    /// Whether the data section was read to its end (a file cut after it lost no message).
    data_end: bool,
}

/// What [`Messages::next`] found: a message, or the end of the file.
type Next = std::result::Result<Option<(u16, MessageHeader, Vec<u8>)>, String>;

/// The bag file: `path`, or the one .mcap file in the folder rosbag2 records into.
pub fn bag_file(path: &Path) -> Result<PathBuf> {
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    let mut found = Vec::new();
    for entry in std::fs::read_dir(path).map_err(|e| Error::io(path, e))? {
        let p = entry.map_err(|e| Error::io(path, e))?.path();
        if p.extension().is_some_and(|e| e == "mcap") {
            found.push(p);
        }
    }
    match &found[..] {
        [one] => Ok(one.clone()),
        [] => Err(Error::Invalid(format!(
            "{}: a folder without a .mcap file (a bag in the sqlite3 format? convert it with `ros2 bag convert`)",
            path.display()
        ))),
        _ => Err(Error::Invalid(format!(
            "{}: {} .mcap files (a split bag): pass one of them",
            path.display(),
            found.len()
        ))),
    }
}

impl Messages {
    fn open(path: &Path) -> Result<Self> {
        let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut magic = [0u8; 8];
        let n = file.read(&mut magic).map_err(|e| Error::io(path, e))?;
        if &magic[..n] != mcap::MAGIC {
            return Err(Error::Invalid(format!(
                "{}: not an MCAP file (it does not start with the MCAP magic; a ROS 2 bag in the sqlite3 format converts with `ros2 bag convert`)",
                path.display()
            )));
        }
        file.seek(std::io::SeekFrom::Start(0))
            .map_err(|e| Error::io(path, e))?;
        // Non-chunk records (a message) larger than an image file may be are corrupt lengths.
        // A chunk's CRC is checked before any of its messages is handed out: without that, an
        // uncompressed chunk's damaged images would be decoded and only the chunk's end fail.
        let options = LinearReaderOptions::default()
            .with_record_length_limit(super::MAX_IMAGE_BYTES as usize)
            .with_validate_chunk_crcs(true)
            .with_prevalidate_chunk_crcs(true);
        Ok(Messages {
            file,
            reader: LinearReader::new_with_options(options),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            data_end: false,
        })
    }

    /// The next message, its data copied only where `keep` says so of its channel (else
    /// empty); schemas and channels are collected on the way. The error is the reader's (the
    /// file is cut, or not MCAP).
    fn next(&mut self, keep: impl Fn(&Channel) -> bool) -> Next {
        while let Some(event) = self.reader.next_event() {
            match event.map_err(|e| e.to_string())? {
                LinearReadEvent::ReadRequest(n) => {
                    let read = self
                        .file
                        .read(self.reader.insert(n))
                        .map_err(|e| e.to_string())?;
                    self.reader.notify_read(read);
                }
                LinearReadEvent::Record { opcode, data } => {
                    match mcap::parse_record(opcode, data).map_err(|e| e.to_string())? {
                        Record::Schema { header, .. } => {
                            self.schemas.insert(header.id, header.name);
                        }
                        Record::Channel(c) => {
                            let schema =
                                self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                            let content = Content::of(&schema, &c.message_encoding);
                            self.channels.insert(
                                c.id,
                                Channel {
                                    topic: c.topic,
                                    schema,
                                    encoding: c.message_encoding,
                                    content,
                                },
                            );
                        }
                        Record::Message { header, data } => {
                            let id = header.channel_id;
                            let data = match self.channels.get(&id).is_some_and(&keep) {
                                true => data.into_owned(),
                                false => Vec::new(),
                            };
                            return Ok(Some((id, header, data)));
                        }
                        Record::DataEnd(_) => self.data_end = true,
                        _ => {}
                    }
                }
            }
        }
        Ok(None)
    }
}

/// A header stamp as seconds.
fn seconds((sec, nanosec): (i32, u32)) -> f64 {
    sec as f64 + nanosec as f64 * 1e-9
}

/// std_msgs/Header: (stamp, frame_id).
fn read_header(r: &mut CdrReader) -> CdrResult<((i32, u32), String)> {
    let sec = r.i32("header.stamp.sec")?;
    let nanosec = r.u32("header.stamp.nanosec")?;
    Ok(((sec, nanosec), r.string("header.frame_id")?))
}

/// The encodings of sensor_msgs/Image posefm reads, with their bytes per pixel.
const ENCODINGS: [(&str, usize); 6] = [
    ("rgb8", 3),
    ("bgr8", 3),
    ("rgba8", 4),
    ("bgra8", 4),
    ("mono8", 1),
    ("mono16", 2),
];

/// A sensor_msgs/Image, its pixels borrowed.
struct RawImage<'a> {
    width: u32,
    height: u32,
    encoding: &'static str,
    bytes_per_pixel: usize,
    big_endian: bool,
    step: usize,
    data: &'a [u8],
}

/// Parses a sensor_msgs/Image and checks its encoding and sizes: (stamp, image).
fn parse_raw(bytes: &[u8]) -> CdrResult<((i32, u32), RawImage<'_>)> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, _) = read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let encoding = r.string("encoding")?;
    let big_endian = r.u8("is_bigendian")? != 0;
    let step = r.u32("step")? as usize;
    let data = r.bytes("data")?;
    let Some(&(encoding, bpp)) = ENCODINGS.iter().find(|(e, _)| *e == encoding) else {
        return Err(format!(
            "encoding '{encoding}' is not supported (rgb8, bgr8, rgba8, bgra8, mono8 or mono16)"
        ));
    };
    if width == 0 || height == 0 {
        return Err(format!("a {width}x{height} image has no pixels"));
    }
    let row = width as usize * bpp;
    if step < row {
        return Err(format!(
            "step {step} is shorter than a row of {width} {encoding} pixels ({row} bytes)"
        ));
    }
    if data.len() as u64 != step as u64 * height as u64 {
        return Err(format!(
            "data holds {} bytes, but {height} rows of step {step} are {} bytes",
            data.len(),
            step as u64 * height as u64
        ));
    }
    let raw = RawImage {
        width,
        height,
        encoding,
        bytes_per_pixel: bpp,
        big_endian,
        step,
        data,
    };
    Ok((stamp, raw))
}

/// Parses a sensor_msgs/CompressedImage: (stamp, format, data).
fn parse_compressed(bytes: &[u8]) -> CdrResult<((i32, u32), String, &[u8])> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, _) = read_header(&mut r)?;
    let format = r.string("format")?;
    let data = r.bytes("data")?;
    // image_transport writes e.g. "jpeg", "png" or "bgr8; jpeg compressed bgr8".
    let lower = format.to_ascii_lowercase();
    let (name, magic): (&str, &[u8]) = if lower.contains("jpeg") || lower.contains("jpg") {
        ("JPEG", &[0xFF, 0xD8])
    } else if lower.contains("png") {
        ("PNG", b"\x89PNG")
    } else {
        return Err(format!("format '{format}' is not supported (jpeg or png)"));
    };
    if !data.starts_with(magic) {
        return Err(format!(
            "format '{format}', but the {} data bytes are not {name}",
            data.len()
        ));
    }
    Ok((stamp, format, data))
}

/// The pixels of a raw image as RGBA8, converted exactly as the same image read from a PNG
/// file (through the `image` crate's conversions).
fn raw_to_image(raw: &RawImage) -> Image {
    use image::{DynamicImage, ImageBuffer};
    let (w, h, bpp) = (raw.width, raw.height, raw.bytes_per_pixel);
    let mut packed = Vec::with_capacity(w as usize * h as usize * bpp);
    for row in raw.data.chunks(raw.step).take(h as usize) {
        packed.extend_from_slice(&row[..w as usize * bpp]);
    }
    let swap_rb = |px: &mut [u8]| px.swap(0, 2);
    let img = match raw.encoding {
        "rgb8" | "bgr8" => {
            if raw.encoding == "bgr8" {
                packed.chunks_exact_mut(3).for_each(swap_rb);
            }
            DynamicImage::ImageRgb8(ImageBuffer::from_raw(w, h, packed).expect("sized"))
        }
        "rgba8" | "bgra8" => {
            if raw.encoding == "bgra8" {
                packed.chunks_exact_mut(4).for_each(swap_rb);
            }
            DynamicImage::ImageRgba8(ImageBuffer::from_raw(w, h, packed).expect("sized"))
        }
        "mono16" => {
            let values = packed
                .chunks_exact(2)
                .map(|b| match raw.big_endian {
                    true => u16::from_be_bytes([b[0], b[1]]),
                    false => u16::from_le_bytes([b[0], b[1]]),
                })
                .collect();
            DynamicImage::ImageLuma16(ImageBuffer::from_raw(w, h, values).expect("sized"))
        }
        _ => DynamicImage::ImageLuma8(ImageBuffer::from_raw(w, h, packed).expect("sized")),
    };
    Image {
        width: w,
        height: h,
        // Moves the buffer of rgba8 / bgra8 images instead of copying it.
        rgba: img.into_rgba8().into_raw(),
    }
}

/// Reads an image message's header without decoding pixels: (stamp, size).
fn image_header(kind: ImageType, bytes: &[u8]) -> CdrResult<((i32, u32), (u32, u32))> {
    match kind {
        ImageType::Raw => parse_raw(bytes).map(|(stamp, raw)| (stamp, (raw.width, raw.height))),
        ImageType::Compressed => {
            let (stamp, _, data) = parse_compressed(bytes)?;
            let size = image::ImageReader::new(std::io::Cursor::new(data))
                .with_guessed_format()
                .map_err(|e| e.to_string())?
                .into_dimensions()
                .map_err(|e| format!("cannot read the image header: {e}"))?;
            Ok((stamp, size))
        }
    }
}

/// Decodes an image message to RGBA8.
fn decode_image(kind: ImageType, bytes: &[u8]) -> CdrResult<Image> {
    match kind {
        ImageType::Raw => parse_raw(bytes).map(|(_, raw)| raw_to_image(&raw)),
        ImageType::Compressed => {
            let (_, _, data) = parse_compressed(bytes)?;
            decode_frame(data)
        }
    }
}

/// Parses a sensor_msgs/CameraInfo into the camera: (width, height, intrinsics).
fn parse_camera_info(bytes: &[u8]) -> CdrResult<(u32, u32, Intrinsics)> {
    let mut r = CdrReader::new(bytes)?;
    read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    if width == 0 || height == 0 {
        return Err(format!(
            "a {width}x{height} camera: the calibrated image size must have pixels"
        ));
    }
    let model = r.string("distortion_model")?;
    let d = r.f64_seq("d")?;
    let k: [f64; 9] = r.f64_array("k")?;
    r.f64_array::<9>("r")?;
    r.f64_array::<12>("p")?;
    let binning = (r.u32("binning_x")?, r.u32("binning_y")?);
    let roi = [
        r.u32("roi.x_offset")?,
        r.u32("roi.y_offset")?,
        r.u32("roi.height")?,
        r.u32("roi.width")?,
    ];
    if binning.0 > 1 || binning.1 > 1 || roi != [0; 4] && roi != [0, 0, height, width] {
        return Err(format!("binning {}x{} and region of interest {roi:?} are not supported (only full images, binning 0 or 1)", binning.0, binning.1));
    }
    let coefficients = |n: usize| -> CdrResult<Vec<f64>> {
        match d.len() {
            0 => Ok(vec![0.0; n]),
            m if m == n => Ok(d.clone()),
            m => Err(format!(
                "distortion_model '{model}' has {n} coefficients, d holds {m}"
            )),
        }
    };
    let distortion = match model.as_str() {
        "" | "none" if d.iter().all(|v| *v == 0.0) => Distortion::None,
        "" | "none" => {
            return Err(format!(
                "distortion_model '{model}' names no lens model, but d holds {d:?} (plumb_bob, rational_polynomial or equidistant)"
            ))
        }
        "plumb_bob" => Distortion::RadialTangential(coefficients(5)?.try_into().expect("5")),
        "rational_polynomial" => {
            Distortion::RationalPolynomial(coefficients(8)?.try_into().expect("8"))
        }
        "equidistant" => Distortion::Equidistant(coefficients(4)?.try_into().expect("4")),
        other => {
            return Err(format!(
                "distortion_model '{other}' is not supported (plumb_bob, rational_polynomial or equidistant)"
            ))
        }
    };
    if k.iter().all(|v| *v == 0.0) {
        return Err("k is all zero: the camera is not calibrated".into());
    }
    let intrinsics = Intrinsics::new(k[0], k[4], k[2], k[5])
        .and_then(|i| i.with_distortion(distortion))
        .map_err(|e| format!("k: {e}"))?;
    Ok((width, height, intrinsics))
}

/// What a bag holds per topic, in the order the channels appear.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicSummary {
    pub topic: String,
    /// The message type (schema name), e.g. `sensor_msgs/msg/Image`.
    pub schema: String,
    /// The message encoding, `cdr` for ROS 2.
    pub encoding: String,
    pub messages: usize,
    /// Log times of the first and last message, nanoseconds.
    pub first_ns: u64,
    pub last_ns: u64,
}

impl TopicSummary {
    /// Messages per second over the topic's span of log times; None for fewer than 2.
    pub fn rate(&self) -> Option<f64> {
        let span = self.last_ns.saturating_sub(self.first_ns) as f64 * 1e-9;
        (self.messages >= 2 && span > 0.0).then(|| (self.messages - 1) as f64 / span)
    }
}

/// The topics of a bag; a bag cut short is an error naming the topic and message where it ends.
pub fn summary(path: &Path) -> Result<(Vec<TopicSummary>, Option<String>)> {
    let path = &bag_file(path)?;
    let mut messages = Messages::open(path)?;
    let mut topics: BTreeMap<u16, TopicSummary> = BTreeMap::new();
    let mut last: Option<(u16, usize)> = None;
    let mut damaged_summary = None;
    loop {
        let found = match messages.next(|_| false) {
            Ok(found) => found,
            // Every message was read, as a run would read them: listed, with a note.
            Err(e) if messages.data_end => {
                damaged_summary = Some(summary_lost(&e));
                break;
            }
            Err(e) => return Err(cut_short(path, &topics, last, &e)),
        };
        let Some((id, header, _)) = found else { break };
        let t = topics.entry(id).or_insert_with(|| {
            let c = messages.channels.get(&id);
            TopicSummary {
                topic: c.map_or(format!("(channel {id})"), |c| c.topic.clone()),
                schema: c.map_or(String::new(), |c| c.schema.clone()),
                encoding: c.map_or(String::new(), |c| c.encoding.clone()),
                messages: 0,
                first_ns: header.log_time,
                last_ns: header.log_time,
            }
        });
        t.messages += 1;
        t.first_ns = t.first_ns.min(header.log_time);
        t.last_ns = t.last_ns.max(header.log_time);
        last = Some((id, t.messages - 1));
    }
    // Channels without messages are listed too.
    for (id, c) in &messages.channels {
        topics.entry(*id).or_insert(TopicSummary {
            topic: c.topic.clone(),
            schema: c.schema.clone(),
            encoding: c.encoding.clone(),
            messages: 0,
            first_ns: 0,
            last_ns: 0,
        });
    }
    Ok((topics.into_values().collect(), damaged_summary))
}

/// The error of a bag whose reading failed after message `last` (channel, index).
fn cut_short(
    path: &Path,
    topics: &BTreeMap<u16, TopicSummary>,
    last: Option<(u16, usize)>,
    why: &str,
) -> Error {
    let after = match last {
        Some((id, i)) => format!(
            "after message {i} of {}",
            topics.get(&id).map_or("?", |t| t.topic.as_str())
        ),
        None => "before the first message".into(),
    };
    Error::Invalid(format!(
        "{}: truncated or corrupt {after}: {why}",
        path.display()
    ))
}

/// `posefm bag-info`: one line per topic (type, messages, rate), then the totals.
pub fn info_text(path: &Path) -> Result<String> {
    let path = &bag_file(path)?;
    let (topics, damaged_summary) = summary(path)?;
    let width = topics
        .iter()
        .map(|t| t.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let type_width = topics
        .iter()
        .map(|t| t.schema.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let mut s = format!(
        "{:width$}  {:type_width$}  {:>8}  {:>9}\n",
        "topic", "type", "messages", "rate [Hz]"
    );
    for t in &topics {
        let rate = t.rate().map_or("-".into(), |r| format!("{r:.3}"));
        let kind = if Content::is_image(Content::of(&t.schema, &t.encoding)) {
            "  (images)"
        } else {
            ""
        };
        s.push_str(&format!(
            "{:width$}  {:type_width$}  {:>8}  {:>9}{kind}\n",
            t.topic, t.schema, t.messages, rate
        ));
    }
    let total: usize = topics.iter().map(|t| t.messages).sum();
    let with = topics.iter().filter(|t| t.messages > 0);
    let first = with.clone().map(|t| t.first_ns).min().unwrap_or(0);
    let last = with.map(|t| t.last_ns).max().unwrap_or(0);
    s.push_str(&format!(
        "# {}: {} topics, {total} messages over {:.3} s\n",
        path.display(),
        topics.len(),
        last.saturating_sub(first) as f64 * 1e-9
    ));
    if let Some(note) = damaged_summary {
        s.push_str(&format!("# note: {note}\n"));
    }
    Ok(s)
}

/// An image message found while listing, before the topic is chosen.
struct Listed {
    /// Header stamp, or (with a zero or unreadable stamp) the log time.
    stamp: (i32, u32),
    /// The header stamp was zero (unset by the publisher).
    zero_stamp: bool,
    header: std::result::Result<(u32, u32), String>,
}

/// The camera_info topic beside an image topic: `/cam/image_raw` and
/// `/cam/image_raw/compressed` have `/cam/camera_info`.
pub fn camera_info_topic(image_topic: &str) -> String {
    let base = image_topic
        .strip_suffix("/compressed")
        .unwrap_or(image_topic);
    match base.rsplit_once('/') {
        Some((dir, _)) => format!("{dir}/camera_info"),
        None => "camera_info".into(),
    }
}

/// A bag's image topic as a sequence: the frames are the topic's messages in file order,
/// timestamped by their header stamps; the camera is `intrinsics`, else the first
/// sensor_msgs/CameraInfo on the matching camera_info topic (its size the calibrated size, which
/// the run scales to the frames). `topic` chooses the image topic
/// (needed when there are several). Messages that cannot be read are frames whose
/// [`BagMessage::header`] says why (so `--skip-bad-frames` can leave them out); a bag cut short
/// ends with one such frame.
pub fn sequence(
    path: &Path,
    topic: Option<&str>,
    intrinsics: Option<Intrinsics>,
    range: FrameRange,
) -> Result<Sequence> {
    let path = &bag_file(path)?;
    let mut messages = Messages::open(path)?;
    let mut listed: BTreeMap<u16, Vec<Listed>> = BTreeMap::new();
    // Messages per image channel, for the listing in errors (the others' data is not read).
    let mut counts: BTreeMap<u16, usize> = BTreeMap::new();
    let mut camera_infos: BTreeMap<String, std::result::Result<(u32, u32, Intrinsics), String>> =
        BTreeMap::new();
    let mut notes = Vec::new();
    let cut = loop {
        // Only the data read below is copied: images of the chosen topic (of every image
        // topic when none is chosen) and each camera's first CameraInfo.
        let chosen = |c: &Channel| topic.is_none_or(|t| c.topic == t);
        let wanted = |c: &Channel| match c.content {
            Some(Content::Image(_)) => chosen(c),
            Some(Content::CameraInfo) => !camera_infos.contains_key(&c.topic),
            None => false,
        };
        let (id, header, data) = match messages.next(wanted) {
            Ok(Some(m)) => m,
            Ok(None) => break None,
            Err(e) => break Some(e),
        };
        let Some(channel) = messages.channels.get(&id) else {
            continue;
        };
        match channel.content {
            Some(Content::Image(_)) if !chosen(channel) => *counts.entry(id).or_default() += 1,
            Some(Content::Image(kind)) => {
                *counts.entry(id).or_default() += 1;
                let list = listed.entry(id).or_default();
                let log_time = (
                    (header.log_time / 1_000_000_000) as i32,
                    (header.log_time % 1_000_000_000) as u32,
                );
                let at = |e: String| format!("{} message {}: {e}", channel.topic, list.len());
                let entry = match image_header(kind, &data) {
                    Ok((stamp, size)) => Listed {
                        stamp: if stamp == (0, 0) { log_time } else { stamp },
                        zero_stamp: stamp == (0, 0),
                        header: Ok(size),
                    },
                    Err(e) => Listed {
                        stamp: log_time,
                        zero_stamp: false,
                        header: Err(at(e)),
                    },
                };
                list.push(entry);
            }
            Some(Content::CameraInfo) if !camera_infos.contains_key(&channel.topic) => {
                let info = parse_camera_info(&data)
                    .map_err(|e| format!("{} message 0: {e}", channel.topic));
                camera_infos.insert(channel.topic.clone(), info);
            }
            _ => {}
        }
    };
    if let (Some(e), true) = (&cut, messages.data_end) {
        notes.push(format!("{}: {}", path.display(), summary_lost(e)));
    }

    // One channel per image topic: the first (a merged bag can hold a topic on several).
    let mut image_topics: Vec<(u16, &Channel)> = Vec::new();
    for (id, c) in &messages.channels {
        if Content::is_image(c.content) && image_topics.iter().all(|(_, t)| t.topic != c.topic) {
            image_topics.push((*id, c));
        }
    }
    // Topics after a cut are unknown: the errors that list the topics say so.
    let lost = match (&cut, messages.data_end) {
        (Some(e), false) => {
            format!("; the bag cannot be read past the records listed (truncated or corrupt): {e}")
        }
        _ => String::new(),
    };
    let listing = || {
        image_topics
            .iter()
            .map(|(id, c)| {
                let n = counts.get(id).copied().unwrap_or(0);
                format!("{} ({}, {n} messages)", c.topic, c.schema)
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (id, channel) = match topic {
        Some(wanted) => match image_topics.iter().find(|(_, c)| c.topic == wanted) {
            Some(found) => *found,
            None => {
                let why = match messages.channels.values().find(|c| c.topic == wanted) {
                    Some(c) if c.encoding != "cdr" => format!(
                        "topic {wanted} is encoded as '{}', not cdr (ROS 2)",
                        c.encoding
                    ),
                    Some(c) => format!(
                        "topic {wanted} holds {}, not sensor_msgs/msg/Image or CompressedImage",
                        c.schema
                    ),
                    None => format!("no topic {wanted}"),
                };
                return Err(Error::Invalid(format!(
                    "{}: {why}; image topics: {}{lost}",
                    path.display(),
                    if image_topics.is_empty() {
                        "none".into()
                    } else {
                        listing()
                    }
                )));
            }
        },
        None => match image_topics[..] {
            [only] => only,
            [] => {
                let all: Vec<String> = messages
                    .channels
                    .values()
                    .map(|c| format!("{} ({})", c.topic, c.schema))
                    .collect();
                return Err(Error::Invalid(format!(
                    "{}: no sensor_msgs/msg/Image or CompressedImage topic in CDR (topics: {}){lost}",
                    path.display(),
                    if all.is_empty() {
                        "none".into()
                    } else {
                        all.join(", ")
                    }
                )));
            }
            _ => {
                return Err(Error::Invalid(format!(
                    "{}: {} image topics: {}; choose one with --topic{lost}",
                    path.display(),
                    image_topics.len(),
                    listing()
                )))
            }
        },
    };
    let others: Vec<String> = messages
        .channels
        .iter()
        .filter(|(i, c)| **i != id && c.topic == channel.topic && Content::is_image(c.content))
        .map(|(i, _)| i.to_string())
        .collect();
    if !others.is_empty() {
        notes.push(format!(
            "{}: {} is on {} channels: the frames are channel {id}'s messages, not those of channel {}",
            path.display(),
            channel.topic,
            others.len() + 1,
            others.join(", ")
        ));
    }
    let mut list = listed.remove(&id).unwrap_or_default();
    if let (Some(e), false) = (&cut, messages.data_end) {
        // The messages after the cut are lost: the first of them is a frame that cannot be read.
        list.push(Listed {
            stamp: list.last().map_or((0, 0), |l| l.stamp),
            zero_stamp: false,
            header: Err(cannot_read_on(&channel.topic, list.len(), e)),
        });
    }
    if list.iter().any(|l| l.zero_stamp) {
        notes.push(format!(
            "{}: {} has messages with a zero header stamp: their log time is taken instead",
            path.display(),
            channel.topic
        ));
    }
    let frames: Vec<Frame> = list
        .into_iter()
        .enumerate()
        .map(|(index, l)| Frame {
            path: path.to_path_buf(),
            timestamp: Some(seconds(l.stamp)),
            message: Some(BagMessage {
                topic: channel.topic.clone(),
                channel: id,
                index,
                stamp: l.stamp,
                header: l.header,
            }),
        })
        .collect();
    if frames.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: {} has no messages",
            path.display(),
            channel.topic
        )));
    }
    let info_topic = camera_info_topic(&channel.topic);
    let (intrinsics, calibrated_size) = match intrinsics {
        Some(k) => (k, None),
        None => {
            let (k, size) = camera_from_info(path, &info_topic, &camera_infos, &mut notes)?;
            (k, Some(size))
        }
    };
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    let mut seq = Sequence::select(name, frames, range, intrinsics)?;
    seq.calibrated_size = calibrated_size;
    seq.notes = notes;
    Ok(seq)
}

/// The camera of the CameraInfo on `info_topic`; its size must be the images'.
fn camera_from_info(
    path: &Path,
    info_topic: &str,
    infos: &BTreeMap<String, std::result::Result<(u32, u32, Intrinsics), String>>,
    notes: &mut Vec<String>,
) -> Result<(Intrinsics, CalibratedSize)> {
    let (w, h, k) = match infos.get(info_topic) {
        Some(Ok(info)) => *info,
        Some(Err(e)) => return Err(Error::Invalid(format!("{}: {e}", path.display()))),
        None => {
            let others: Vec<&str> = infos.keys().map(String::as_str).collect();
            let others = match others.is_empty() {
                true => String::new(),
                false => format!(" (CameraInfo topics: {})", others.join(", ")),
            };
            return Err(Error::Invalid(format!(
                "{}: no sensor_msgs/msg/CameraInfo on {info_topic}{others}: pass the camera with --calib FILE or --intrinsics fx,fy,cx,cy",
                path.display()
            )));
        }
    };
    notes.push(format!(
        "{}: camera from {info_topic}: fx={} fy={} cx={} cy={}{}",
        path.display(),
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        match k.distortion {
            Distortion::None => String::new(),
            lens => format!(", {lens}"),
        }
    ));
    // Checked against the frames by the run, as a --calib file's stated size is.
    let size = CalibratedSize {
        width: w,
        height: h,
        source: format!("{}: {info_topic}", path.display()),
    };
    Ok((k, size))
}

/// Decodes a bag's image messages as the stream reaches them: one linear pass over the file,
/// forward only.
pub struct BagImages {
    path: PathBuf,
    topic: String,
    channel: u16,
    messages: Messages,
    /// Index of the next message of the channel.
    next: usize,
}

impl BagImages {
    /// The images of the channel `first` (a frame of the sequence) is on.
    pub fn open(path: &Path, first: &BagMessage) -> Result<Self> {
        Ok(BagImages {
            path: path.to_path_buf(),
            topic: first.topic.clone(),
            channel: first.channel,
            messages: Messages::open(path)?,
            next: 0,
        })
    }

    /// Decodes message `index` of the channel (indices must increase from call to call).
    pub fn load(&mut self, index: usize) -> Result<Image> {
        let bad = |msg: String| Error::Image {
            path: self.path.clone(),
            msg,
        };
        loop {
            // Only message `index` is copied out of the file.
            let (channel, wanted) = (self.channel, self.next == index);
            let found = self
                .messages
                .next(|c| wanted && c.topic == self.topic)
                .map_err(|e| bad(cannot_read_on(&self.topic, self.next, &e)))?;
            let Some((id, _, data)) = found else {
                return Err(bad(format!(
                    "{} message {index}: not in the bag (it has {})",
                    self.topic, self.next
                )));
            };
            if id != channel {
                continue;
            }
            let Some(Content::Image(kind)) =
                self.messages.channels.get(&id).and_then(|c| c.content)
            else {
                continue;
            };
            let i = self.next;
            self.next += 1;
            if i == index {
                return decode_image(kind, &data)
                    .map_err(|e| bad(format!("{} message {i}: {e}", self.topic)));
            }
        }
    }
}

/// Why reading stopped after every message was read.
fn summary_lost(e: &str) -> String {
    format!("the summary after the messages is truncated or corrupt (every message was read): {e}")
}

/// Why message `index` of `topic` and all after it are lost.
fn cannot_read_on(topic: &str, index: usize, e: &str) -> String {
    format!(
        "{topic} message {index}: the bag cannot be read from here on (truncated or corrupt): {e}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::bag_cdr::CdrWriter;

    fn raw_image(encoding: &str, w: u32, h: u32, step: u32, data: &[u8]) -> Vec<u8> {
        let mut c = CdrWriter::new();
        c.i32(5);
        c.u32(7);
        c.string("cam");
        c.u32(h);
        c.u32(w);
        c.string(encoding);
        c.u8(0);
        c.u32(step);
        c.bytes(data);
        c.finish()
    }

    #[test]
    fn raw_images_convert_as_files_do() {
        // 2x1 bgr8 with a padded step: blue then red.
        let msg = raw_image("bgr8", 2, 1, 8, &[255, 0, 0, 0, 0, 255, 9, 9]);
        let (stamp, raw) = parse_raw(&msg).unwrap();
        assert_eq!(stamp, (5, 7));
        assert_eq!(raw_to_image(&raw).rgba, [0, 0, 255, 255, 255, 0, 0, 255]);
        let mono16 = raw_image("mono16", 1, 1, 2, &[0xff, 0xff]);
        let (_, raw) = parse_raw(&mono16).unwrap();
        assert_eq!(raw_to_image(&raw).rgba, [255, 255, 255, 255]);
        let bad = raw_image("yuv422", 1, 1, 2, &[0, 0]);
        assert_eq!(
            parse_raw(&bad).err().unwrap(),
            "encoding 'yuv422' is not supported (rgb8, bgr8, rgba8, bgra8, mono8 or mono16)"
        );
        let short = raw_image("rgb8", 2, 2, 6, &[0; 11]);
        assert_eq!(
            parse_raw(&short).err().unwrap(),
            "data holds 11 bytes, but 2 rows of step 6 are 12 bytes"
        );
    }

    fn camera_info(model: &str, d: &[f64]) -> Vec<u8> {
        let mut c = CdrWriter::new();
        c.i32(5);
        c.u32(7);
        c.string("cam");
        c.u32(480);
        c.u32(640);
        c.string(model);
        c.u32(d.len() as u32);
        c.f64s(d);
        c.f64s(&[500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0]);
        c.f64s(&[0.0; 9 + 12]);
        // binning_x, binning_y, roi (x_offset, y_offset, height, width, do_rectify).
        (0..6).for_each(|_| c.u32(0));
        c.u8(0);
        c.finish()
    }

    #[test]
    fn camera_info_lens_models() {
        let lens = |model: &str, d: &[f64]| {
            parse_camera_info(&camera_info(model, d)).map(|c| c.2.distortion)
        };
        let d5 = [0.1, -0.2, 0.001, 0.002, 0.05];
        assert_eq!(lens("plumb_bob", &d5), Ok(Distortion::RadialTangential(d5)));
        // An empty d is an uncalibrated lens: all coefficients zero.
        assert_eq!(
            lens("plumb_bob", &[]),
            Ok(Distortion::RadialTangential([0.0; 5]))
        );
        assert_eq!(lens("", &[0.0; 5]), Ok(Distortion::None));
        assert_eq!(
            lens("", &d5),
            Err("distortion_model '' names no lens model, but d holds [0.1, -0.2, 0.001, 0.002, 0.05] (plumb_bob, rational_polynomial or equidistant)".into())
        );
        assert_eq!(
            lens("equidistant", &d5),
            Err("distortion_model 'equidistant' has 4 coefficients, d holds 5".into())
        );
        // height sits after the CDR header (4 bytes), the stamp (8) and frame_id "cam" (8).
        let mut no_size = camera_info("plumb_bob", &d5);
        no_size[20..24].copy_from_slice(&0u32.to_le_bytes());
        assert_eq!(
            parse_camera_info(&no_size).err().unwrap(),
            "a 640x0 camera: the calibrated image size must have pixels"
        );
        assert_eq!(
            lens("fisheye62", &d5),
            Err("distortion_model 'fisheye62' is not supported (plumb_bob, rational_polynomial or equidistant)".into())
        );
    }

    #[test]
    fn camera_info_topics() {
        assert_eq!(camera_info_topic("/cam/image_raw"), "/cam/camera_info");
        assert_eq!(
            camera_info_topic("/cam/left/image_raw/compressed"),
            "/cam/left/camera_info"
        );
    }
}
