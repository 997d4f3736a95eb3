//! `posefm bag-info`: the topics of a bag with their message types, counts and rates.

use std::collections::BTreeMap;
use std::path::Path;

use super::container::{bag_file, summary_lost, Content, Messages};
use crate::error::{Error, Result};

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
