//! A bag's image topic as a sequence (`posefm run --bag`): the frames listed in one pass over
//! the bag (every image message's header and size, the camera from the bag's CameraInfo), and
//! [`BagImages`], which decodes them as the stream reaches them in a second pass.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::container::{bag_file, summary_lost, Channel, Content, Messages};
use super::messages::{decode_image, image_header, parse_camera_info};
use crate::error::{Error, Result};
use crate::geometry::{Distortion, Intrinsics};
use crate::io::calib::CalibratedSize;
use crate::io::image::Image;
use crate::io::sequence::{BagMessage, Frame, FrameRange, Sequence};

/// A header stamp as seconds.
fn seconds((sec, nanosec): (i32, u32)) -> f64 {
    sec as f64 + nanosec as f64 * 1e-9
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
            index,
            path: path.to_path_buf(),
            timestamp: Some(seconds(l.stamp)),
            message: Some(BagMessage {
                topic: channel.topic.clone(),
                channel: id,
                index,
                stamp: l.stamp,
                header: l.header,
            }),
            video: None,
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

/// Why message `index` of `topic` and all after it are lost.
fn cannot_read_on(topic: &str, index: usize, e: &str) -> String {
    format!(
        "{topic} message {index}: the bag cannot be read from here on (truncated or corrupt): {e}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_info_topics() {
        assert_eq!(camera_info_topic("/cam/image_raw"), "/cam/camera_info");
        assert_eq!(
            camera_info_topic("/cam/left/image_raw/compressed"),
            "/cam/left/camera_info"
        );
    }
}
