//! The MCAP container: a bag file's schemas, channels and messages in file order, read with the
//! `mcap` crate's linear reader (any chunk compression it knows, chunk CRCs checked before a
//! message is handed out), and what posefm reads of each channel.

use std::collections::BTreeMap;
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

use mcap::records::{op, MessageHeader, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::messages::ImageType;
use crate::error::{Error, Result};
use crate::io::MAX_IMAGE_BYTES;

/// What posefm reads from a channel: images or the camera, in CDR (ROS 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Content {
    Image(ImageType),
    CameraInfo,
}

impl Content {
    pub(super) fn of(schema: &str, encoding: &str) -> Option<Self> {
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

    pub(super) fn is_image(this: Option<Self>) -> bool {
        matches!(this, Some(Content::Image(_)))
    }
}

/// `pkg/Name` (ROS 1 style) as `pkg/msg/Name`, the form rosbag2 writes.
pub(super) fn normalised_type(schema: &str) -> String {
    match schema.split('/').collect::<Vec<_>>()[..] {
        [pkg, name] => format!("{pkg}/msg/{name}"),
        _ => schema.to_string(),
    }
}

/// A channel of the bag: its topic, message type (schema name) and encoding, and what of it
/// posefm reads (decided once, when the channel record is read).
#[derive(Clone, Debug)]
pub(super) struct Channel {
    pub(super) topic: String,
    pub(super) schema: String,
    pub(super) encoding: String,
    pub(super) content: Option<Content>,
}

/// The messages of a bag file in file order, decompressed and owned.
pub(super) struct Messages {
    file: std::fs::File,
    reader: LinearReader,
    schemas: BTreeMap<u16, String>,
    pub(super) channels: BTreeMap<u16, Channel>,
    /// Whether the data section was read to its end (a file cut after it lost no message).
    pub(super) data_end: bool,
}

/// What [`Messages::next`] found: a message, or the end of the file.
pub(super) type Next = std::result::Result<Option<(u16, MessageHeader, Vec<u8>)>, String>;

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
    pub(super) fn open(path: &Path) -> Result<Self> {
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
            .with_record_length_limit(MAX_IMAGE_BYTES as usize)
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
    pub(super) fn next(&mut self, keep: impl Fn(&Channel) -> bool) -> Next {
        while let Some(event) = self.reader.next_event() {
            match event.map_err(|e| e.to_string())? {
                LinearReadEvent::ReadRequest(n) => {
                    let read = self
                        .file
                        .read(self.reader.insert(n))
                        .map_err(|e| e.to_string())?;
                    self.reader.notify_read(read);
                }
                // Only the records read here are parsed: mcap's parser of the others panics on
                // some damaged ones (an attachment shorter than its header, found by fuzzing).
                LinearReadEvent::Record { opcode, .. }
                    if !matches!(
                        opcode,
                        op::SCHEMA | op::CHANNEL | op::MESSAGE | op::DATA_END
                    ) => {}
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

/// Why reading stopped after every message was read.
pub(super) fn summary_lost(e: &str) -> String {
    format!("the summary after the messages is truncated or corrupt (every message was read): {e}")
}
