//! MCAP bags with rosbag2's conventions: profile `ros2`, schemas `ros2msg` named
//! `pkg/msg/Name`, message encoding `cdr`, `offered_qos_profiles` channel metadata,
//! zstd chunks with indexes.

mod reader;
mod writer;

pub use reader::{BagMessage, BagReader, ChannelInfo, ReadOrder};
pub use writer::{BagWriter, QosKind};

/// Errors of reading or writing a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a readable MCAP file: {source}")]
    Open { path: String, source: mcap::McapError },
    #[error("{path}: corrupted or truncated after {messages_read} message(s) (last log time {last_log_time_ns} ns): {source}")]
    Corrupt { path: String, messages_read: u64, last_log_time_ns: u64, source: mcap::McapError },
    #[error("{path}: message {index} on {topic}: channel {channel_id} is not defined in the file")]
    UnknownChannel { path: String, index: u64, topic: String, channel_id: u16 },
    #[error("writing {path}: {source}")]
    Write { path: String, source: mcap::McapError },
    #[error("decoding message on {topic} at {log_time_ns} ns: {source}")]
    Decode { topic: String, log_time_ns: u64, source: crate::msgs::CdrError },
    #[error("message on {topic} has type {actual}, expected {expected}")]
    WrongType { topic: String, actual: String, expected: String },
    #[error("encoding the message on {topic}: {reason}")]
    Encode { topic: String, reason: String },
    #[error("{output} is the input bag {input}: writing it would destroy the bag being read; choose another output")]
    SameFile { input: String, output: String },
}

/// Refuses `output` when it is the file `input` (the same device and inode, whatever the
/// path, links included): creating it would truncate the bag while it is read.
pub fn ensure_not_input(input: &std::path::Path, output: &std::path::Path) -> Result<(), BagError> {
    use std::os::unix::fs::MetadataExt;
    let (Ok(i), Ok(o)) = (std::fs::metadata(input), std::fs::metadata(output)) else { return Ok(()) };
    if (i.dev(), i.ino()) == (o.dev(), o.ino()) {
        return Err(BagError::SameFile { input: input.display().to_string(), output: output.display().to_string() });
    }
    Ok(())
}
