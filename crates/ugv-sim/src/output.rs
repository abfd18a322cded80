//! Files of a simulated drive, each written under a temporary name and renamed into place
//! only when complete, so an interrupted run never leaves a half-written log that looks whole.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use ugv_formats::msg::{ros1_definition, Ros1Definition};
use ugv_formats::write::mcap::{McapCompression, McapRos1Writer};
use ugv_formats::write::pcap::PcapWriter;
use ugv_formats::write::ros1bag::{BagCompression, BagWriter};

use crate::drive::SimError;

/// A file being written: its final path and the temporary one.
#[derive(Debug)]
pub struct Pending {
    /// Where it ends up.
    pub path: PathBuf,
    tmp: PathBuf,
}

impl Pending {
    /// Creates `dir/name` as `dir/.name.partial`.
    pub fn create(dir: &Path, name: &str) -> Result<(Pending, BufWriter<File>), SimError> {
        let path = dir.join(name);
        let tmp = dir.join(format!(".{name}.partial"));
        if let Some(parent) = tmp.parent() {
            std::fs::create_dir_all(parent).map_err(|e| SimError::io(parent, e))?;
        }
        let f = File::create(&tmp).map_err(|e| SimError::io(&tmp, e))?;
        Ok((Pending { path, tmp }, BufWriter::with_capacity(1 << 20, f)))
    }

    /// Flushes to disk and renames into place.
    pub fn commit(self, f: BufWriter<File>) -> Result<PathBuf, SimError> {
        let file = f
            .into_inner()
            .map_err(|e| SimError::io(&self.tmp, e.into_error()))?;
        file.sync_all().map_err(|e| SimError::io(&self.tmp, e))?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| SimError::io(&self.path, e))?;
        Ok(self.path)
    }
}

/// The topics a drive writes, in connection order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Topic {
    /// `/camera/image_raw/compressed`.
    Jpeg,
    /// `/camera/image_raw`.
    Raw,
    /// `/camera/camera_info`.
    Info,
    /// `/velodyne_packets`.
    Scan,
    /// `/teleop/cmd_vel`.
    Cmd,
    /// `/wheel/odom`.
    Wheel,
    /// `/vo/odom`.
    Vo,
    /// `/gt/pose`.
    Gt,
    /// `/imu`.
    Imu,
    /// `/tf`.
    Tf,
    /// `/tf_static`.
    TfStatic,
}

impl Topic {
    /// All topics.
    pub const ALL: [Topic; 11] = [
        Topic::Jpeg,
        Topic::Raw,
        Topic::Info,
        Topic::Scan,
        Topic::Cmd,
        Topic::Wheel,
        Topic::Vo,
        Topic::Gt,
        Topic::Imu,
        Topic::Tf,
        Topic::TfStatic,
    ];

    /// Topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Jpeg => "/camera/image_raw/compressed",
            Topic::Raw => "/camera/image_raw",
            Topic::Info => "/camera/camera_info",
            Topic::Scan => "/velodyne_packets",
            Topic::Cmd => "/teleop/cmd_vel",
            Topic::Wheel => "/wheel/odom",
            Topic::Vo => "/vo/odom",
            Topic::Gt => "/gt/pose",
            Topic::Imu => "/imu",
            Topic::Tf => "/tf",
            Topic::TfStatic => "/tf_static",
        }
    }

    /// ROS1 message type.
    pub fn msg_type(self) -> &'static str {
        match self {
            Topic::Jpeg => "sensor_msgs/CompressedImage",
            Topic::Raw => "sensor_msgs/Image",
            Topic::Info => "sensor_msgs/CameraInfo",
            Topic::Scan => "velodyne_msgs/VelodyneScan",
            Topic::Cmd => "geometry_msgs/Twist",
            Topic::Wheel | Topic::Vo => "nav_msgs/Odometry",
            Topic::Gt => "geometry_msgs/PoseStamped",
            Topic::Imu => "sensor_msgs/Imu",
            Topic::Tf | Topic::TfStatic => "tf2_msgs/TFMessage",
        }
    }
}

/// The bag and MCAP writers, fed the same serialized messages.
pub struct LogSinks {
    bag: Option<(Pending, BagWriter<BufWriter<File>>, Vec<u32>)>,
    mcap: Option<(Pending, McapRos1Writer<BufWriter<File>>, Vec<u16>)>,
}

fn definitions(topics: &[Topic]) -> Result<Vec<Ros1Definition>, SimError> {
    topics
        .iter()
        .map(|t| {
            ros1_definition(t.msg_type())
                .expect("every simulated topic has a built-in ROS1 definition")
                .map_err(|e| SimError::Encode(e.to_string()))
        })
        .collect()
}

impl LogSinks {
    /// Opens `drive.bag` and/or `drive.mcap` in `dir` with connections for `topics`.
    pub fn open(
        dir: &Path,
        topics: &[Topic],
        bag: Option<BagCompression>,
        mcap: Option<McapCompression>,
    ) -> Result<LogSinks, SimError> {
        let defs = definitions(topics)?;
        let latch = |t: &Topic| *t == Topic::TfStatic;
        let bag = match bag {
            Some(c) => {
                let (p, f) = Pending::create(dir, "drive.bag")?;
                let mut w = BagWriter::new(f, c).map_err(|e| SimError::io(&p.path, e))?;
                w.set_chunk_threshold(4 << 20);
                let ids = topics
                    .iter()
                    .zip(&defs)
                    .map(|(t, d)| w.add_connection(t.name(), d, latch(t)))
                    .collect();
                Some((p, w, ids))
            }
            None => None,
        };
        let mcap = if let Some(c) = mcap {
            let (p, f) = Pending::create(dir, "drive.mcap")?;
            let mut w = McapRos1Writer::new(f, c).map_err(|e| SimError::io(&p.path, e))?;
            let mut ids = Vec::new();
            for (t, d) in topics.iter().zip(&defs) {
                ids.push(
                    w.add_channel(t.name(), d, latch(t))
                        .map_err(|e| SimError::io(&p.path, e))?,
                );
            }
            Some((p, w, ids))
        } else {
            None
        };
        Ok(LogSinks { bag, mcap })
    }

    /// Writes one message (topic index into the `topics` given to `open`).
    pub fn write(
        &mut self,
        topic: usize,
        recv_ns: i64,
        stamp_ns: i64,
        data: &[u8],
    ) -> Result<(), SimError> {
        if let Some((p, w, ids)) = &mut self.bag {
            w.write(ids[topic], recv_ns, data)
                .map_err(|e| SimError::io(&p.path, e))?;
        }
        if let Some((p, w, ids)) = &mut self.mcap {
            w.write(ids[topic], recv_ns, stamp_ns, data)
                .map_err(|e| SimError::io(&p.path, e))?;
        }
        Ok(())
    }

    /// Finishes both files and renames them into place.
    pub fn finish(self) -> Result<Vec<PathBuf>, SimError> {
        let mut out = Vec::new();
        if let Some((p, w, _)) = self.bag {
            let f = w.finish().map_err(|e| SimError::io(&p.path, e))?;
            out.push(p.commit(f)?);
        }
        if let Some((p, w, _)) = self.mcap {
            let f = w.finish().map_err(|e| SimError::io(&p.path, e))?;
            out.push(p.commit(f)?);
        }
        Ok(out)
    }
}

/// A pcap capture of the LiDAR's UDP stream.
pub struct PcapSink {
    pending: Pending,
    w: PcapWriter<BufWriter<File>>,
}

impl PcapSink {
    /// Opens `dir/velodyne.pcap`.
    pub fn open(dir: &Path) -> Result<PcapSink, SimError> {
        let (pending, f) = Pending::create(dir, "velodyne.pcap")?;
        let w = PcapWriter::new(f).map_err(|e| SimError::io(&pending.path, e))?;
        Ok(PcapSink { pending, w })
    }

    /// Appends a datagram from the sensor (192.168.1.201) broadcast to `port`.
    pub fn write(&mut self, time_ns: i64, port: u16, payload: &[u8]) -> Result<(), SimError> {
        use ugv_formats::write::pcap::Endpoint;
        let src = Endpoint {
            ip: [192, 168, 1, 201],
            port,
        };
        let dst = Endpoint {
            ip: [255, 255, 255, 255],
            port,
        };
        self.w
            .write_udp(time_ns, src, dst, payload)
            .map_err(|e| SimError::io(&self.pending.path, e))
    }

    /// Finishes and renames into place.
    pub fn finish(self) -> Result<PathBuf, SimError> {
        let f = self
            .w
            .finish()
            .map_err(|e| SimError::io(&self.pending.path, e))?;
        self.pending.commit(f)
    }
}

/// A line-oriented text file (TUM trajectories, CSV truth).
pub struct TextSink {
    pending: Pending,
    w: BufWriter<File>,
}

impl TextSink {
    /// Opens `dir/name` and writes `header` (may be empty).
    pub fn open(dir: &Path, name: &str, header: &str) -> Result<TextSink, SimError> {
        let (pending, mut w) = Pending::create(dir, name)?;
        w.write_all(header.as_bytes())
            .map_err(|e| SimError::io(&pending.path, e))?;
        Ok(TextSink { pending, w })
    }

    /// Appends a line (without its newline).
    pub fn line(&mut self, s: &str) -> Result<(), SimError> {
        self.w
            .write_all(s.as_bytes())
            .and_then(|_| self.w.write_all(b"\n"))
            .map_err(|e| SimError::io(&self.pending.path, e))
    }

    /// Finishes and renames into place.
    pub fn finish(self) -> Result<PathBuf, SimError> {
        self.pending.commit(self.w)
    }
}

/// A stamp in ns as exact decimal seconds (TUM files).
pub fn seconds(ns: i64) -> String {
    format!(
        "{}.{:09}",
        ns.div_euclid(1_000_000_000),
        ns.rem_euclid(1_000_000_000)
    )
}
