//! CAN frames, the bus they go over, and can-utils' candump log format.
//!
//! A [`CanBus`] sends and receives classic (≤ 8-byte, 11-bit id) frames. Three buses:
//! [`SocketCanBus`] (Linux SocketCAN, the hardware), [`CandumpBus`] (`--dry-run`: every frame
//! it would send is written as a candump log line `(sec.usec) IFACE ID#HEX`, nothing is
//! received) and [`MemoryBus`] (tests: sent frames are kept, received ones are queued).

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::error::Error;

/// One classic CAN frame: an 11-bit identifier and up to 8 data bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CanFrame {
    /// Identifier (standard, 11 bits).
    pub id: u16,
    /// Payload, at most 8 bytes.
    pub data: Vec<u8>,
}

impl CanFrame {
    /// A frame of `id` and `data` (8 bytes for every frame this crate sends).
    pub fn new(id: u16, data: [u8; 8]) -> Self {
        Self {
            id,
            data: data.to_vec(),
        }
    }

    /// The payload as exactly 8 bytes (zero-padded), for decoders.
    pub fn data8(&self) -> [u8; 8] {
        let mut out = [0u8; 8];
        for (o, b) in out.iter_mut().zip(&self.data) {
            *o = *b;
        }
        out
    }

    /// The candump log line of this frame sent on `iface` at `at`.
    pub fn candump_line(&self, at: SystemTime, iface: &str) -> String {
        let t = at.duration_since(UNIX_EPOCH).unwrap_or_default();
        let hex: String = self.data.iter().map(|b| format!("{b:02X}")).collect();
        format!(
            "({}.{:06}) {iface} {:03X}#{hex}",
            t.as_secs(),
            t.subsec_micros(),
            self.id
        )
    }

    /// Parses a candump log line back into (seconds, interface, frame).
    pub fn parse_candump(line: &str) -> Option<(f64, String, CanFrame)> {
        let mut parts = line.split_whitespace();
        let stamp = parts.next()?.strip_prefix('(')?.strip_suffix(')')?;
        let iface = parts.next()?.to_owned();
        let (id, hex) = parts.next()?.split_once('#')?;
        let id = u16::from_str_radix(id, 16).ok()?;
        if hex.len() % 2 != 0 || hex.len() > 16 {
            return None;
        }
        let data = (0..hex.len() / 2)
            .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok())
            .collect::<Option<Vec<u8>>>()?;
        Some((stamp.parse().ok()?, iface, CanFrame { id, data }))
    }
}

/// A CAN interface.
pub trait CanBus: Send {
    /// The interface's name (e.g. `can0`).
    fn name(&self) -> &str;
    /// Sends one frame.
    fn send(&mut self, frame: &CanFrame) -> Result<(), Error>;
    /// The next received frame, waiting at most `timeout`; `None` when nothing came.
    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, Error>;
}

/// Linux SocketCAN.
pub struct SocketCanBus {
    socket: socketcan::CanSocket,
    name: String,
}

impl SocketCanBus {
    /// Opens interface `iface` (configured beforehand: `ip link set can0 up type can bitrate
    /// 500000`).
    pub fn open(iface: &str) -> Result<Self, Error> {
        use socketcan::Socket;
        let socket = socketcan::CanSocket::open(iface).map_err(|source| Error::Can {
            iface: iface.into(),
            source,
        })?;
        Ok(Self {
            socket,
            name: iface.into(),
        })
    }
}

impl CanBus for SocketCanBus {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), Error> {
        use socketcan::{EmbeddedFrame, Socket, StandardId};
        let id = StandardId::new(frame.id).ok_or_else(|| Error::BadFrame {
            iface: self.name.clone(),
            reason: format!("id {:#x} is not an 11-bit identifier", frame.id),
        })?;
        let f = socketcan::CanFrame::new(id, &frame.data).ok_or_else(|| Error::BadFrame {
            iface: self.name.clone(),
            reason: format!("{} data bytes", frame.data.len()),
        })?;
        self.socket.write_frame(&f).map_err(|source| Error::Can {
            iface: self.name.clone(),
            source,
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, Error> {
        use socketcan::{EmbeddedFrame, Frame, Socket};
        match self.socket.read_frame_timeout(timeout) {
            Ok(f) => Ok(Some(CanFrame {
                id: (f.raw_id() & 0x7ff) as u16,
                data: f.data().to_vec(),
            })),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(None)
            }
            Err(source) => Err(Error::Can {
                iface: self.name.clone(),
                source,
            }),
        }
    }
}

/// `--dry-run`: frames are written to a candump log instead of a bus; nothing is received.
pub struct CandumpBus {
    name: String,
    out: Arc<Mutex<std::io::BufWriter<std::fs::File>>>,
    path: PathBuf,
}

impl CandumpBus {
    /// A bus named `iface` logging to a shared candump file (two buses may share one).
    pub fn new(
        iface: &str,
        out: Arc<Mutex<std::io::BufWriter<std::fs::File>>>,
        path: &Path,
    ) -> Self {
        Self {
            name: iface.into(),
            out,
            path: path.to_path_buf(),
        }
    }

    /// Creates the candump file.
    pub fn create(path: &Path) -> Result<Arc<Mutex<std::io::BufWriter<std::fs::File>>>, Error> {
        let f = std::fs::File::create(path).map_err(|source| Error::Io {
            source,
            path: path.to_path_buf(),
        })?;
        Ok(Arc::new(Mutex::new(std::io::BufWriter::new(f))))
    }
}

impl CanBus for CandumpBus {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), Error> {
        let line = frame.candump_line(SystemTime::now(), &self.name);
        let mut out = self.out.lock().map_err(|_| Error::BadFrame {
            iface: self.name.clone(),
            reason: "candump writer poisoned".into(),
        })?;
        writeln!(out, "{line}")
            .and_then(|()| out.flush())
            .map_err(|source| Error::Io {
                source,
                path: self.path.clone(),
            })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, Error> {
        std::thread::sleep(timeout.min(Duration::from_millis(1)));
        Ok(None)
    }
}

/// An in-memory bus for tests: what is sent is kept; what is pushed is received in order.
#[derive(Clone, Default)]
pub struct MemoryBus {
    name: String,
    sent: Arc<Mutex<Vec<CanFrame>>>,
    inbox: Arc<Mutex<VecDeque<CanFrame>>>,
}

impl MemoryBus {
    /// A bus named `iface`.
    pub fn new(iface: &str) -> Self {
        Self {
            name: iface.into(),
            ..Self::default()
        }
    }

    /// Frames sent so far.
    pub fn sent(&self) -> Vec<CanFrame> {
        self.sent.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Queues a frame to be received.
    pub fn push(&self, frame: CanFrame) {
        if let Ok(mut q) = self.inbox.lock() {
            q.push_back(frame);
        }
    }
}

impl CanBus for MemoryBus {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), Error> {
        if let Ok(mut s) = self.sent.lock() {
            s.push(frame.clone());
        }
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<CanFrame>, Error> {
        Ok(self.inbox.lock().ok().and_then(|mut q| q.pop_front()))
    }
}

/// Big-endian field helpers shared by the codecs.
pub(crate) fn put_i16(b: &mut [u8; 8], at: usize, v: i16) {
    b[at..at + 2].copy_from_slice(&v.to_be_bytes());
}

pub(crate) fn put_i32(b: &mut [u8; 8], at: usize, v: i32) {
    b[at..at + 4].copy_from_slice(&v.to_be_bytes());
}

pub(crate) fn get_i16(b: &[u8; 8], at: usize) -> i16 {
    i16::from_be_bytes([b[at], b[at + 1]])
}

pub(crate) fn get_u16(b: &[u8; 8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}

pub(crate) fn get_i32(b: &[u8; 8], at: usize) -> i32 {
    i32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Rounds and saturates to i16.
pub(crate) fn sat_i16(x: f64) -> i16 {
    x.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// Rounds and saturates to i32.
pub(crate) fn sat_i32(x: f64) -> i32 {
    x.round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candump_lines_round_trip() {
        let f = CanFrame::new(0x111, [0x01, 0x2C, 0xFF, 0x38, 0, 0, 0, 0]);
        let at = UNIX_EPOCH + Duration::from_micros(1_700_000_000_123_456);
        let line = f.candump_line(at, "can0");
        assert_eq!(line, "(1700000000.123456) can0 111#012CFF3800000000");
        let (t, iface, back) = CanFrame::parse_candump(&line).unwrap();
        assert_eq!((iface.as_str(), back), ("can0", f));
        assert!((t - 1_700_000_000.123456).abs() < 1e-6);
        assert!(CanFrame::parse_candump("(1.0) can0 111#ABC").is_none());
        assert!(CanFrame::parse_candump("garbage").is_none());
    }

    #[test]
    fn memory_bus_keeps_and_delivers() {
        let mut bus = MemoryBus::new("vcan0");
        let f = CanFrame::new(0x221, [0; 8]);
        bus.send(&f).unwrap();
        assert_eq!(bus.sent(), vec![f.clone()]);
        bus.push(f.clone());
        assert_eq!(bus.recv(Duration::ZERO).unwrap(), Some(f));
        assert_eq!(bus.recv(Duration::ZERO).unwrap(), None);
    }

    #[test]
    fn saturating_fields() {
        assert_eq!(sat_i16(1e9), i16::MAX);
        assert_eq!(sat_i16(-2.5), -3);
        assert_eq!(sat_i32(-1e12), i32::MIN);
    }
}
