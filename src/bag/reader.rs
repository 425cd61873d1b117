use std::collections::{BTreeSet, HashMap};
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
use mcap::sans_io::message_reader::{MessageReadEvent, MessageReader};
use mcap::sans_io::LinearReaderOptions;

use super::BagError;
use crate::msgs::{decode, RosMessage};

/// A topic of a bag: its channel, type and definition.
#[derive(Debug, Clone)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub type_name: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    /// The schema's text (`ros2msg`, `ros2idl`), as UTF-8.
    pub definition: String,
    /// The schema's bytes as recorded (what a copy writes: a binary schema survives).
    pub schema_data: Vec<u8>,
    pub metadata: std::collections::BTreeMap<String, String>,
}

/// One message of a bag, still encoded.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub channel: Arc<ChannelInfo>,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Vec<u8>,
}

impl BagMessage {
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// Decodes the payload as `T`, checking that the channel's type is `T`.
    pub fn decode<T: RosMessage>(&self) -> Result<T, BagError> {
        if crate::msgs::canonical_type_name(&self.channel.type_name) != T::type_name() {
            return Err(BagError::WrongType {
                topic: self.channel.topic.clone(),
                actual: self.channel.type_name.clone(),
                expected: T::type_name(),
            });
        }
        decode(&self.data).map_err(|source| BagError::Decode {
            topic: self.channel.topic.clone(),
            log_time_ns: self.log_time_ns,
            source,
        })
    }
}

/// The order messages come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadOrder {
    /// Log-time order from the chunk indexes (the file is complete).
    LogTime,
    /// File order: the summary is missing or damaged (a truncated recording), so the data
    /// section is scanned record by record up to the first damaged one.
    FileRecovery,
}

/// The largest chunk or record the reader decompresses; a damaged index claiming more is an
/// error, not an allocation.
const RECORD_LIMIT: usize = 1 << 30;

/// Reads an MCAP bag (memory-mapped), streaming messages one at a time.
pub struct BagReader {
    path: String,
    map: memmap2::Mmap,
    summary: Option<mcap::Summary>,
    summary_problem: Option<String>,
}

impl BagReader {
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path_str = path.as_ref().display().to_string();
        let file = File::open(&path).map_err(|source| BagError::Io { path: path_str.clone(), source })?;
        // SAFETY: the map is read-only; a file truncated while mapped would fault, which is the
        // same contract every MCAP tool has.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|source| BagError::Io { path: path_str.clone(), source })?;
        if map.len() < 8 || &map[..8] != mcap::MAGIC {
            return Err(BagError::Open { path: path_str, source: mcap::McapError::BadMagic });
        }
        let (summary, summary_problem) = match mcap::Summary::read(&map) {
            Ok(Some(s)) if !s.chunk_indexes.is_empty() || s.stats.as_ref().is_some_and(|st| st.message_count == 0) => (Some(s), None),
            Ok(Some(_)) => (None, Some("the summary has no chunk index".to_string())),
            Ok(None) => (None, Some("the file has no summary".to_string())),
            Err(e) => (None, Some(format!("the summary is unreadable ({e})"))),
        };
        Ok(BagReader { path: path_str, map, summary, summary_problem })
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    /// How messages will be yielded, and why when not in log-time order.
    pub fn order(&self) -> (ReadOrder, Option<&str>) {
        match &self.summary {
            Some(_) => (ReadOrder::LogTime, None),
            None => (ReadOrder::FileRecovery, self.summary_problem.as_deref()),
        }
    }

    /// Iterates over the messages of the given topics (all when `topics` is empty). After an
    /// error the iterator ends; every message before the damage has been yielded.
    pub fn messages(&self, topics: &[&str]) -> Result<Box<dyn Iterator<Item = Result<BagMessage, BagError>> + '_>, BagError> {
        let filter: BTreeSet<String> = topics.iter().map(|t| t.to_string()).collect();
        match &self.summary {
            // mcap's indexed reader reads every channel when none has a topic asked for.
            Some(summary) if !filter.is_empty() && !summary.channels.values().any(|c| filter.contains(&c.topic)) => Ok(Box::new(std::iter::empty())),
            Some(summary) => {
                let mut options = IndexedReaderOptions::new().with_record_length_limit(RECORD_LIMIT);
                if !filter.is_empty() {
                    options = options.include_topics(filter.iter().cloned());
                }
                let reader = IndexedReader::new_with_options(summary, options)
                    .map_err(|source| BagError::Open { path: self.path.clone(), source })?;
                let channels = summary.channels.iter().map(|(id, c)| (*id, Arc::new(channel_info(c)))).collect();
                Ok(Box::new(IndexedIter { bag: self, reader, channels, count: 0, last_time: 0, done: false }))
            }
            None => Ok(Box::new(self.linear(filter))),
        }
    }

    /// All channels: from the summary, or by scanning the file when it has none.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        let mut out: Vec<ChannelInfo> = match &self.summary {
            Some(s) => s.channels.values().map(|c| channel_info(c)).collect(),
            None => {
                let mut seen: HashMap<u16, ChannelInfo> = HashMap::new();
                for m in self.linear(BTreeSet::new()).map_while(Result::ok) {
                    seen.entry(m.channel.id).or_insert_with(|| (*m.channel).clone());
                }
                seen.into_values().collect()
            }
        };
        out.sort_by(|a, b| a.topic.cmp(&b.topic));
        out
    }
}

impl BagReader {
    /// Scans the data section record by record (no index needed). Record lengths are capped,
    /// so a damaged length field is an error rather than a giant allocation.
    fn linear(&self, filter: BTreeSet<String>) -> LinearIter<'_> {
        let options = LinearReaderOptions::default().with_skip_end_magic(true).with_record_length_limit(RECORD_LIMIT);
        LinearIter {
            bag: self,
            reader: MessageReader::new_with_options(options),
            offset: 0,
            filter,
            channels: HashMap::new(),
            count: 0,
            last_time: 0,
            done: false,
        }
    }
}

fn channel_info(c: &mcap::Channel) -> ChannelInfo {
    let (type_name, schema_encoding, schema_data) = match &c.schema {
        Some(s) => (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
        None => (String::new(), String::new(), Vec::new()),
    };
    ChannelInfo {
        id: c.id,
        topic: c.topic.clone(),
        type_name,
        schema_encoding,
        message_encoding: c.message_encoding.clone(),
        definition: String::from_utf8_lossy(&schema_data).into_owned(),
        schema_data,
        metadata: c.metadata.clone(),
    }
}

struct IndexedIter<'a> {
    bag: &'a BagReader,
    reader: IndexedReader,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    count: u64,
    last_time: u64,
    done: bool,
}

impl IndexedIter<'_> {
    fn corrupt(&mut self, source: mcap::McapError) -> Option<Result<BagMessage, BagError>> {
        self.done = true;
        Some(Err(BagError::Corrupt {
            path: self.bag.path.clone(),
            messages_read: self.count,
            last_log_time_ns: self.last_time,
            source,
        }))
    }
}

impl Iterator for IndexedIter<'_> {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        loop {
            let event = match self.reader.next_event()? {
                Ok(IndexedReadEvent::Message { header, data }) => Ok((header, data.to_vec())),
                Ok(IndexedReadEvent::ReadChunkRequest { offset, length }) => Err((offset, length)),
                Err(e) => return self.corrupt(e),
            };
            match event {
                Ok((header, data)) => {
                    let Some(channel) = self.channels.get(&header.channel_id).cloned() else {
                        self.done = true;
                        return Some(Err(BagError::UnknownChannel {
                            path: self.bag.path.clone(),
                            index: self.count,
                            topic: String::new(),
                            channel_id: header.channel_id,
                        }));
                    };
                    self.count += 1;
                    self.last_time = header.log_time;
                    return Some(Ok(BagMessage {
                        channel,
                        log_time_ns: header.log_time,
                        publish_time_ns: header.publish_time,
                        data,
                    }));
                }
                Err((offset, length)) => {
                    let start = offset as usize;
                    let Some(chunk) = start.checked_add(length).and_then(|end| self.bag.map.get(start..end)) else {
                        return self.corrupt(mcap::McapError::UnexpectedEof);
                    };
                    if let Err(e) = self.reader.insert_chunk_record_data(offset, chunk) {
                        return self.corrupt(e);
                    }
                }
            }
        }
    }
}

struct LinearIter<'a> {
    bag: &'a BagReader,
    reader: MessageReader,
    offset: usize,
    filter: BTreeSet<String>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    count: u64,
    last_time: u64,
    done: bool,
}

impl Iterator for LinearIter<'_> {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    return None;
                }
                Some(e) => e,
            };
            match event {
                Ok(MessageReadEvent::ReadRequest(need)) => {
                    let map = &self.bag.map[..];
                    let n = need.min(map.len() - self.offset);
                    if n == 0 {
                        // The file ended inside a record: a truncated recording.
                        self.done = true;
                        return Some(Err(self.corrupt(mcap::McapError::UnexpectedEof)));
                    }
                    self.reader.insert(n).copy_from_slice(&map[self.offset..self.offset + n]);
                    self.reader.notify_read(n);
                    self.offset += n;
                }
                Ok(MessageReadEvent::Message(m)) => {
                    self.count += 1;
                    self.last_time = m.log_time;
                    if !self.filter.is_empty() && !self.filter.contains(&m.channel.topic) {
                        continue;
                    }
                    let channel = self.channels.entry(m.channel.id).or_insert_with(|| Arc::new(channel_info(&m.channel))).clone();
                    return Some(Ok(BagMessage {
                        channel,
                        log_time_ns: m.log_time,
                        publish_time_ns: m.publish_time,
                        data: m.data.into_owned(),
                    }));
                }
                Err(source) => {
                    self.done = true;
                    return Some(Err(self.corrupt(source)));
                }
            }
        }
    }
}

impl LinearIter<'_> {
    fn corrupt(&self, source: mcap::McapError) -> BagError {
        BagError::Corrupt { path: self.bag.path.clone(), messages_read: self.count, last_log_time_ns: self.last_time, source }
    }
}
