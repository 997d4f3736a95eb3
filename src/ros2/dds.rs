//! The DDS side of the node, through RustDDS (a pure-Rust DDS, so no ROS install): a domain
//! participant bound to the interfaces it is given, ROS 2's topic and type names, its QoS
//! profiles, and messages carried as their CDR bytes. The bytes are parsed and written by
//! `io::bag`'s CDR code, so a live message reads as the same message in a bag does.

use std::net::IpAddr;

use rustdds::no_key::{
    DataReader, DataWriter, Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter,
};
use rustdds::policy::{Durability, History, Reliability};
use rustdds::{
    DomainParticipant, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder,
    RepresentationIdentifier, TopicKind,
};

use crate::error::{Error, Result};

/// A message as CDR bytes with their 4-byte encapsulation header, as a bag stores it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Cdr(pub Vec<u8>);

/// RustDDS's adapter for [`Cdr`]: the payload is kept as it came, and written as given.
pub struct CdrAdapter;

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CdrAdapterError(String);

const ENCODINGS: [RepresentationIdentifier; 2] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
];

impl DeserializerAdapter<Cdr> for CdrAdapter {
    type Error = CdrAdapterError;
    type Decoded = Cdr;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &ENCODINGS
    }

    fn transform_decoded(decoded: Cdr) -> Cdr {
        decoded
    }
}

/// Puts the encapsulation header back in front of the payload.
#[derive(Clone)]
pub struct CdrDecoder;

impl<'de> Decode<'de, Cdr> for CdrDecoder {
    type Error = CdrAdapterError;

    fn decode_bytes(
        self,
        bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> std::result::Result<Cdr, CdrAdapterError> {
        let mut message = Vec::with_capacity(bytes.len() + 4);
        message.extend_from_slice(&encoding.to_bytes());
        message.extend_from_slice(&[0, 0]);
        message.extend_from_slice(bytes);
        Ok(Cdr(message))
    }
}

impl DefaultDecoder<Cdr> for CdrAdapter {
    type Decoder = CdrDecoder;
    const DECODER: CdrDecoder = CdrDecoder;
}

impl SerializerAdapter<Cdr> for CdrAdapter {
    type Error = CdrAdapterError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    /// The payload after the header; `io::bag::cdr::CdrWriter` writes little-endian CDR.
    fn to_bytes(value: &Cdr) -> std::result::Result<rustdds::bytes::Bytes, CdrAdapterError> {
        match value.0.get(..4) {
            Some([0, 1, 0, 0]) => Ok(rustdds::bytes::Bytes::copy_from_slice(&value.0[4..])),
            _ => Err(CdrAdapterError("not little-endian CDR".into())),
        }
    }
}

/// ROS 2's QoS profiles as its drivers and nodes use them.
pub mod qos {
    use super::*;

    /// rclcpp's SensorDataQoS: best effort, volatile, keep last `depth` (5 by default).
    pub fn sensor_data(depth: i32) -> QosPolicies {
        QosPolicyBuilder::new()
            .reliability(Reliability::BestEffort)
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth })
            .build()
    }

    /// The default of a ROS 2 publisher: reliable, volatile, keep last 10.
    pub fn reliable(depth: i32) -> QosPolicies {
        QosPolicyBuilder::new()
            .reliability(Reliability::Reliable {
                max_blocking_time: rustdds::Duration::from_millis(100),
            })
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth })
            .build()
    }
}

/// A DDS domain participant with one publisher and one subscriber.
pub struct Bus {
    participant: DomainParticipant,
    publisher: rustdds::Publisher,
    subscriber: rustdds::Subscriber,
}

impl Bus {
    /// Joins `domain` on the interfaces of `networks` only (multicast joins, sends and the
    /// locators it advertises; its sockets still bind to the wildcard address).
    pub fn open(domain: u16, networks: &[IpAddr]) -> Result<Self> {
        let fail =
            |what: &str, e: String| Error::Invalid(format!("DDS domain {domain}: {what}: {e}"));
        let mut builder = DomainParticipantBuilder::new(domain);
        if !networks.is_empty() {
            builder = builder.with_only_networks(networks.iter().copied());
        }
        let participant = builder
            .build()
            .map_err(|e| fail("cannot join", e.to_string()))?;
        let publisher = participant
            .create_publisher(&QosPolicyBuilder::new().build())
            .map_err(|e| fail("no publisher", e.to_string()))?;
        let subscriber = participant
            .create_subscriber(&QosPolicyBuilder::new().build())
            .map_err(|e| fail("no subscriber", e.to_string()))?;
        Ok(Bus {
            participant,
            publisher,
            subscriber,
        })
    }

    fn topic(&self, name: &str, type_name: &str, qos: &QosPolicies) -> Result<rustdds::Topic> {
        self.participant
            .create_topic(dds_topic(name), dds_type(type_name), qos, TopicKind::NoKey)
            .map_err(|e| Error::Invalid(format!("topic {name}: {e}")))
    }

    /// A reader of ROS 2 topic `name` (e.g. /camera/image_raw) of type `type_name` (e.g.
    /// sensor_msgs/Image).
    pub fn reader(
        &self,
        name: &str,
        type_name: &str,
        qos: QosPolicies,
    ) -> Result<DataReader<Cdr, CdrAdapter>> {
        let topic = self.topic(name, type_name, &qos)?;
        self.subscriber
            .create_datareader_no_key::<Cdr, CdrAdapter>(&topic, Some(qos))
            .map_err(|e| Error::Invalid(format!("cannot subscribe to {name}: {e}")))
    }

    pub fn writer(
        &self,
        name: &str,
        type_name: &str,
        qos: QosPolicies,
    ) -> Result<DataWriter<Cdr, CdrAdapter>> {
        let topic = self.topic(name, type_name, &qos)?;
        self.publisher
            .create_datawriter_no_key::<Cdr, CdrAdapter>(&topic, Some(qos))
            .map_err(|e| Error::Invalid(format!("cannot publish on {name}: {e}")))
    }
}

/// ROS 2's DDS topic of a topic name: /camera/image_raw is rt/camera/image_raw.
pub fn dds_topic(name: &str) -> String {
    format!("rt/{}", name.trim_start_matches('/'))
}

/// ROS 2's DDS type of a message type: sensor_msgs/Image is sensor_msgs::msg::dds_::Image_.
pub fn dds_type(type_name: &str) -> String {
    let (package, message) = type_name.split_once('/').unwrap_or(("", type_name));
    format!("{package}::msg::dds_::{message}_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros2_names_as_dds_names() {
        assert_eq!(dds_topic("/camera/image_raw"), "rt/camera/image_raw");
        assert_eq!(
            dds_type("nav_msgs/Odometry"),
            "nav_msgs::msg::dds_::Odometry_"
        );
    }

    /// A message goes out as its payload and comes back with its encapsulation header.
    #[test]
    fn cdr_passes_through() {
        let message = Cdr(vec![0, 1, 0, 0, 7, 0, 0, 0]);
        let payload = <CdrAdapter as SerializerAdapter<Cdr>>::to_bytes(&message).unwrap();
        assert_eq!(&payload[..], &[7, 0, 0, 0]);
        let back = CdrDecoder
            .decode_bytes(&payload, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(back, message);
        assert!(<CdrAdapter as SerializerAdapter<Cdr>>::to_bytes(&Cdr(vec![0, 0, 0, 0])).is_err());
    }
}
