use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use super::BagError;
use crate::msgs::{encode, RosMessage};

/// The QoS a channel was offered with, written as rosbag2's `offered_qos_profiles` YAML so
/// `ros2 bag play` republishes with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QosKind {
    /// Reliable, volatile, keep last 10 (ROS 2's default).
    Reliable,
    /// Best effort, volatile, keep last 5 (`rmw_qos_profile_sensor_data`).
    SensorData,
    /// Reliable, transient local, keep last 1 (`/tf_static`).
    Latched,
}

impl QosKind {
    pub fn offered_qos_yaml(self) -> String {
        let (reliability, durability, depth) = match self {
            QosKind::Reliable => (1, 2, 10),
            QosKind::SensorData => (2, 2, 5),
            QosKind::Latched => (1, 1, 1),
        };
        // rosbag2's encoding: history 1 = keep last; reliability 1 reliable / 2 best effort;
        // durability 1 transient local / 2 volatile; liveliness 1 automatic; 0/0 = infinite.
        let inf = "\n    sec: 9223372036\n    nsec: 854775807";
        format!(
            "- history: 1\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n  \
             deadline:{inf}\n  lifespan:{inf}\n  liveliness: 1\n  liveliness_lease_duration:{inf}\n  \
             avoid_ros_namespace_conventions: false"
        )
    }
}

/// Writes an MCAP bag. Channels are created on first use of a topic.
pub struct BagWriter {
    path: String,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, (u16, String)>,
    messages: u64,
}

impl BagWriter {
    pub fn create(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path_str = path.as_ref().display().to_string();
        if let Some(dir) = path.as_ref().parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| BagError::Io { path: path_str.clone(), source })?;
        }
        let file = File::create(&path).map_err(|source| BagError::Io { path: path_str.clone(), source })?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library("ff3d")
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(|source| BagError::Write { path: path_str.clone(), source })?;
        Ok(BagWriter { path: path_str, writer, channels: HashMap::new(), messages: 0 })
    }

    /// Declares a ROS 2 topic (`ros2msg` schema, CDR messages) with an explicit type and
    /// definition.
    pub fn add_topic(
        &mut self,
        topic: &str,
        type_name: &str,
        definition: &str,
        offered_qos_yaml: &str,
    ) -> Result<u16, BagError> {
        self.declare(topic, type_name, "ros2msg", definition.as_bytes(), "cdr", offered_qos_yaml)
    }

    /// Declares a topic with its schema and message encodings. A schema is shared only by
    /// channels of the same name, encoding and content (mcap coalesces those), so a copied
    /// topic of another version of a type keeps its own definition and ff3d's keep theirs.
    fn declare(&mut self, topic: &str, type_name: &str, schema_encoding: &str, schema_data: &[u8], message_encoding: &str, offered_qos_yaml: &str) -> Result<u16, BagError> {
        if let Some((id, declared)) = self.channels.get(topic) {
            // One channel holds one type: writing another onto it would corrupt the bag.
            if crate::msgs::canonical_type_name(declared) != crate::msgs::canonical_type_name(type_name) {
                return Err(BagError::WrongType { topic: topic.to_string(), actual: type_name.to_string(), expected: declared.clone() });
            }
            return Ok(*id);
        }
        let err = |source| BagError::Write { path: self.path.clone(), source };
        // A channel recorded without a schema (id 0) stays without one.
        let schema_id = if type_name.is_empty() && schema_encoding.is_empty() && schema_data.is_empty() {
            0
        } else {
            self.writer.add_schema(type_name, schema_encoding, schema_data).map_err(err)?
        };
        let mut metadata = BTreeMap::new();
        metadata.insert("offered_qos_profiles".to_string(), offered_qos_yaml.to_string());
        let err = |source| BagError::Write { path: self.path.clone(), source };
        let id = self.writer.add_channel(schema_id, topic, message_encoding, &metadata).map_err(err)?;
        self.channels.insert(topic.to_string(), (id, type_name.to_string()));
        Ok(id)
    }

    /// Writes a message; the topic is declared with `T`'s definition on first use.
    pub fn write<T: RosMessage>(&mut self, topic: &str, qos: QosKind, log_time_ns: u64, msg: &T) -> Result<(), BagError> {
        let id = self.add_topic(topic, &T::type_name(), &T::definition(), &qos.offered_qos_yaml())?;
        self.write_raw(id, log_time_ns, log_time_ns, &encode(msg))
    }

    /// Copies a message read from another bag, declaring its topic on first sight with the
    /// source's type, schema (encoding and bytes), message encoding and offered QoS.
    pub fn copy(&mut self, msg: &super::BagMessage) -> Result<(), BagError> {
        self.copy_as(msg, &msg.channel.topic)
    }

    /// [`copy`](Self::copy) onto another topic name.
    pub fn copy_as(&mut self, msg: &super::BagMessage, topic: &str) -> Result<(), BagError> {
        let ch = &msg.channel;
        let qos = ch.metadata.get("offered_qos_profiles").cloned().unwrap_or_default();
        let id = self.declare(topic, &ch.type_name, &ch.schema_encoding, &ch.schema_data, &ch.message_encoding, &qos)?;
        self.write_raw(id, msg.log_time_ns, msg.publish_time_ns, &msg.data)
    }

    /// Writes an already-encoded CDR payload to a declared channel.
    pub fn write_raw(&mut self, channel_id: u16, log_time_ns: u64, publish_time_ns: u64, data: &[u8]) -> Result<(), BagError> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: 0,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|source| BagError::Write { path: self.path.clone(), source })?;
        self.messages += 1;
        Ok(())
    }

    pub fn message_count(&self) -> u64 {
        self.messages
    }

    /// Writes the summary and closes the file. A bag not finished lacks its index; the
    /// reader still recovers its messages in file order.
    pub fn finish(mut self) -> Result<(), BagError> {
        self.writer.finish().map_err(|source| BagError::Write { path: self.path.clone(), source })?;
        Ok(())
    }
}
