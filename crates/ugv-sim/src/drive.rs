//! The drive loop: one simulated second at a time, the driver and the sequential sensors
//! step in order, camera frames and LiDAR packets are rendered in parallel, and messages are
//! written in receive-time order. Memory holds one second of data, whatever the drive length.

use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::mpsc::SyncSender;
use std::thread::JoinHandle;

use rayon::prelude::*;
use ugv_formats::msg::{
    encode_camera_info, encode_compressed_image, encode_image, encode_imu, encode_odometry,
    encode_pose_stamped, encode_tf, encode_twist, encode_velodyne_scan, CameraInfo,
    CompressedImage, Header, Image, Imu, Odometry, Pose, PoseStamped, Quaternion, Ros1Encoder,
    TfMessage, TransformStamped, Twist, Vector3, VelodynePacket, VelodyneScan,
};
use ugv_formats::write::mcap::McapCompression;
use ugv_formats::write::ros1bag::BagCompression;

use crate::output::{seconds, LogSinks, PcapSink, TextSink, Topic};
use crate::rng::{hash3, unit, Rng};
use crate::route::{lerp, Driver, State, STEP};
use crate::sensors::camera::{encode_jpeg, render, CameraModel, CameraPose};
use crate::sensors::odometry::{quat_rpy, ImuModel, OdomEstimate, VisualOdometry, WheelOdometry};
use crate::sensors::vlp16::{
    data_packet, position_packet, ring_of, LidarClock, TruthPoint, PACKET_LEN, PACKET_NS,
};
use crate::world::{World, WorldKind};

/// What went wrong while simulating.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Writing an output file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Invalid options.
    #[error("{0}")]
    Options(String),
    /// A message or image could not be encoded.
    #[error("encoding: {0}")]
    Encode(String),
}

impl SimError {
    /// Wraps an I/O error with its path.
    pub fn io(path: &Path, source: std::io::Error) -> SimError {
        SimError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Options of one simulated drive.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Which world.
    pub world: WorldKind,
    /// Campus route (`training`, `unseen`); ignored for the corridor.
    pub route: String,
    /// Drive length (s).
    pub seconds: f64,
    /// Seed of everything random.
    pub seed: u64,
    /// Drive start, ns since the epoch (host and true clock).
    pub start_ns: i64,
    /// Write `drive.bag` with this chunk compression.
    pub bag: Option<BagCompression>,
    /// Write `drive.mcap` with this chunk compression.
    pub mcap: Option<McapCompression>,
    /// Write `velodyne.pcap`.
    pub pcap: bool,
    /// Also publish raw `sensor_msgs/Image` frames at this rate (Hz), 0 = none.
    pub raw_image_hz: f64,
    /// Camera model.
    pub camera: CameraModel,
    /// Write ray-cast truth (`truth/`) for the first this many seconds of LiDAR.
    pub truth_seconds: f64,
    /// Leave out the camera and the LiDAR: odometry, IMU, ground truth and steering only,
    /// for fusion experiments (rendering is nearly all of a drive's cost).
    pub odometry_only: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            world: WorldKind::Corridor,
            route: "training".into(),
            seconds: 60.0,
            seed: 1,
            // 2024-05-01T11:59:40Z: the device's top-of-hour counter wraps 20 s in.
            start_ns: 1_714_564_780_000_000_000,
            bag: Some(BagCompression::None),
            mcap: None,
            pcap: false,
            raw_image_hz: 0.0,
            camera: CameraModel::default(),
            truth_seconds: 0.0,
            odometry_only: false,
        }
    }
}

/// What a simulated drive contains.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SimSummary {
    /// World name.
    pub world: String,
    /// Route name.
    pub route: String,
    /// Seed.
    pub seed: u64,
    /// Drive length (s).
    pub seconds: f64,
    /// Start (ns since the epoch).
    pub start_ns: i64,
    /// Distance driven (m).
    pub distance_m: f64,
    /// Completed laps of the route.
    pub laps: u32,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// LiDAR data packets.
    pub lidar_packets: u64,
    /// LiDAR position packets.
    pub position_packets: u64,
    /// Device clock minus host clock at the start (s).
    pub lidar_device_offset_s: f64,
    /// Device clock drift (ppm).
    pub lidar_drift_ppm: f64,
    /// Steering commands by class (|angular.z| ≤ 0.1 rad/s is straight).
    pub steering_balance: BTreeMap<String, u64>,
    /// Share of ground-truth poses per region class (campus).
    pub region_share: BTreeMap<String, f64>,
    /// Files written (relative to the output directory); simulate.json lists them with
    /// sizes and hashes under `outputs`, so they are not serialised twice.
    #[serde(skip)]
    pub files: Vec<String>,
}

struct Msg {
    recv_ns: i64,
    stamp_ns: i64,
    topic: Topic,
    seq: u64,
    data: Vec<u8>,
}

fn latency_ns(topic: Topic, seed: u64, seq: u64) -> i64 {
    let base_us = match topic {
        Topic::Jpeg | Topic::Raw | Topic::Info => 28_000.0,
        Topic::Scan => 2_000.0,
        Topic::Cmd => 0.0,
        Topic::Wheel => 3_000.0,
        Topic::Vo => 40_000.0,
        Topic::Gt => 5_000.0,
        Topic::Imu | Topic::Tf => 1_000.0,
        Topic::TfStatic => 0.0,
    };
    if base_us == 0.0 {
        return 0;
    }
    let jitter = unit(hash3(seed, 500 + topic as u64, seq, 0));
    ((base_us * (0.8 + 0.4 * jitter)) * 1000.0) as i64
}

fn header(stamp_ns: i64, frame: &str, seq: u64) -> Header {
    Header {
        seq: Some(seq as u32),
        stamp_ns,
        frame_id: frame.to_string(),
    }
}

fn q4(q: [f64; 4]) -> Quaternion {
    Quaternion {
        x: q[0],
        y: q[1],
        z: q[2],
        w: q[3],
    }
}

fn odom_msg(e: &OdomEstimate, stamp: i64, seq: u64) -> Odometry {
    let mut m = Odometry {
        header: header(stamp, "odom", seq),
        child_frame_id: "base_link".into(),
        pose: Pose {
            position: Vector3 {
                x: e.x,
                y: e.y,
                z: e.z,
            },
            orientation: q4(quat_rpy(0.0, 0.0, e.yaw)),
        },
        twist: Twist {
            linear: Vector3 {
                x: e.v,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: e.w,
            },
        },
        ..Default::default()
    };
    m.pose_covariance[0] = e.pose_var[0];
    m.pose_covariance[7] = e.pose_var[1];
    m.pose_covariance[14] = 1e6;
    m.pose_covariance[21] = 1e6;
    m.pose_covariance[28] = 1e6;
    m.pose_covariance[35] = e.pose_var[2];
    m.twist_covariance[0] = e.twist_var[0];
    m.twist_covariance[7] = 1e-4;
    m.twist_covariance[14] = 1e6;
    m.twist_covariance[21] = 1e6;
    m.twist_covariance[28] = 1e6;
    m.twist_covariance[35] = e.twist_var[1];
    m
}

fn tum_line(ns: i64, x: f64, y: f64, z: f64, q: [f64; 4]) -> String {
    format!(
        "{} {x:.6} {y:.6} {z:.6} {:.9} {:.9} {:.9} {:.9}",
        seconds(ns),
        q[0],
        q[1],
        q[2],
        q[3]
    )
}

/// Local map origin for GPS sentences and GeoJSON (an arbitrary campus).
pub const ORIGIN_LAT_LON: (f64, f64) = (48.7758, 9.1829);

/// WGS84 (lat, lon) of a map-frame point: equirectangular about [`ORIGIN_LAT_LON`] (x east,
/// y north), exact to centimetres over a campus. Position packets and regions.geojson use it.
pub fn map_to_wgs84(x: f64, y: f64) -> (f64, f64) {
    let (lat0, lon0) = ORIGIN_LAT_LON;
    (
        lat0 + y / 111_320.0,
        lon0 + x / (111_320.0 * lat0.to_radians().cos()),
    )
}

/// The writer thread; joining it hands back the bag/MCAP sinks or the first error.
type Writer = JoinHandle<Result<Option<LogSinks>, SimError>>;

/// A rendered camera frame: frame number, JPEG bytes, and the raw RGB when raw frames are
/// published.
type Frame = (u64, Vec<u8>, Option<Vec<u8>>);

/// A rendered LiDAR data packet: its start time (s), bytes, and ray-cast truth when wanted.
type Packet = (f64, Box<[u8; PACKET_LEN]>, Vec<TruthPoint>);

/// Simulates a drive into `out` (created if missing); `progress` gets simulated seconds done.
///
/// The phases, each a function below: check the options and build the world; open the
/// outputs (bag/MCAP on a writer thread of their own, pcap and text files here); set up the
/// driver and sensors; then one simulated second at a time step the driver and the
/// step-rate sensors, render that second's camera frames and LiDAR packets in parallel,
/// turn them into messages, and hand every message received before the second's end to the
/// writer in receive order; finally close every output and list the files.
pub fn simulate(
    opts: &SimOptions,
    out: &Path,
    progress: &dyn Fn(f64),
) -> Result<SimSummary, SimError> {
    check_options(opts)?;
    std::fs::create_dir_all(out).map_err(|e| SimError::io(out, e))?;
    let world = World::build(opts.world, &opts.route, opts.seed).map_err(SimError::Options)?;

    // Raw frames only when asked for: they are 30x the JPEG bytes.
    let topics: Vec<Topic> = Topic::ALL
        .into_iter()
        .filter(|t| *t != Topic::Raw || opts.raw_image_hz > 0.0)
        .collect();
    let topic_index: BTreeMap<Topic, usize> =
        topics.iter().enumerate().map(|(i, t)| (*t, i)).collect();
    let sinks = if opts.bag.is_some() || opts.mcap.is_some() {
        Some(LogSinks::open(out, &topics, opts.bag, opts.mcap)?)
    } else {
        None
    };
    let (tx, writer) = spawn_writer(sinks, topic_index.clone());
    let mut files = DirectOutputs::open(opts, out)?;

    let mut drive = Drive::new(opts, &world);
    drive.static_transforms();

    let total = opts.seconds;
    let mut batch_start = 0.0f64;
    while batch_start < total {
        let batch_end = (batch_start + 1.0).min(total);
        drive.step_sensors(batch_end, &mut files)?;
        let poses = drive.poses();
        let (frames, packets) = drive.render(batch_end, &poses)?;
        drive.frame_messages(frames);
        drive.lidar_messages(packets, batch_start, batch_end, &poses, &mut files)?;
        let batch = drive.take_received(batch_end);
        if tx.send(batch).is_err() {
            // The writer stopped on an error; join it below to report it.
            break;
        }
        drive.trim_history(batch_end);
        batch_start = batch_end;
        progress(batch_end);
    }
    let mut summary = drive.finish();
    drop(tx);
    let sinks = writer
        .join()
        .map_err(|_| SimError::Encode("the log writer thread panicked".into()))??;
    summary.files = finish_outputs(out, &world, sinks, files)?;
    Ok(summary)
}

/// Refuses options that cannot make a drive.
fn check_options(opts: &SimOptions) -> Result<(), SimError> {
    if !(opts.seconds > 0.0 && opts.seconds <= 86_400.0) {
        return Err(SimError::Options(format!(
            "--seconds {} is out of range, expected 0 < s ≤ 86400",
            opts.seconds
        )));
    }
    if opts.bag.is_none() && opts.mcap.is_none() && !opts.pcap {
        return Err(SimError::Options(
            "nothing to write: choose a bag, MCAP or pcap output".into(),
        ));
    }
    if opts.camera.width % opts.camera.subsample.max(1) != 0
        || opts.camera.height % opts.camera.subsample.max(1) != 0
    {
        return Err(SimError::Options(
            "camera size must be a multiple of the render subsampling".into(),
        ));
    }
    Ok(())
}

/// The bag/MCAP writer. Writing overlaps the next second's rendering on a thread of its
/// own; it gets one second's messages at a time and hands the sinks back when the channel
/// closes.
fn spawn_writer(
    sinks: Option<LogSinks>,
    writer_topics: BTreeMap<Topic, usize>,
) -> (SyncSender<Vec<Msg>>, Writer) {
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<Msg>>(2);
    let writer = std::thread::spawn(move || -> Result<Option<LogSinks>, SimError> {
        let mut sinks = sinks;
        for batch in rx {
            if let Some(s) = sinks.as_mut() {
                for m in batch {
                    s.write(writer_topics[&m.topic], m.recv_ns, m.stamp_ns, &m.data)?;
                }
            }
        }
        Ok(sinks)
    });
    (tx, writer)
}

/// The outputs written on the simulating thread as the drive goes: pcap, TUM trajectories
/// and ray-cast truth.
struct DirectOutputs {
    pcap: Option<PcapSink>,
    tum_gt: TextSink,
    tum_wheel: TextSink,
    tum_vo: TextSink,
    truth_lidar: Option<TextSink>,
    truth_cmd: Option<TextSink>,
}

impl DirectOutputs {
    fn open(opts: &SimOptions, out: &Path) -> Result<DirectOutputs, SimError> {
        let pcap = if opts.pcap {
            Some(PcapSink::open(out)?)
        } else {
            None
        };
        let tum_gt = TextSink::open(out, "gt.tum", "")?;
        let tum_wheel = TextSink::open(out, "wheel.tum", "")?;
        let tum_vo = TextSink::open(out, "vo.tum", "")?;
        let truth_dir = out.join("truth");
        let (truth_lidar, truth_cmd) = if opts.truth_seconds > 0.0 {
            (
                Some(TextSink::open(
                    &truth_dir,
                    "lidar_points.csv",
                    "packet,laser,ring,device_us,azimuth_deg,range_m\n",
                )?),
                Some(TextSink::open(
                    &truth_dir,
                    "cmd_vel.csv",
                    "stamp_ns,recv_ns,linear_x,angular_z\n",
                )?),
            )
        } else {
            (None, None)
        };
        Ok(DirectOutputs {
            pcap,
            tum_gt,
            tum_wheel,
            tum_vo,
            truth_lidar,
            truth_cmd,
        })
    }
}

/// Closes every output and lists the files written, relative to `out`, in the order
/// simulate.json lists them: bag/MCAP, pcap, TUM files, truth, regions.
fn finish_outputs(
    out: &Path,
    world: &World,
    sinks: Option<LogSinks>,
    direct: DirectOutputs,
) -> Result<Vec<String>, SimError> {
    let mut files = Vec::new();
    if let Some(s) = sinks {
        files.extend(s.finish()?);
    }
    if let Some(p) = direct.pcap {
        files.push(p.finish()?);
    }
    files.push(direct.tum_gt.finish()?);
    files.push(direct.tum_wheel.finish()?);
    files.push(direct.tum_vo.finish()?);
    if let Some(t) = direct.truth_lidar {
        files.push(t.finish()?);
    }
    if let Some(t) = direct.truth_cmd {
        files.push(t.finish()?);
    }
    if world.kind == WorldKind::Campus {
        files.push(write_geojson(out, world)?);
    }
    Ok(files
        .iter()
        .map(|p| {
            p.strip_prefix(out)
                .unwrap_or(p)
                .to_string_lossy()
                .into_owned()
        })
        .collect())
}

/// The next sequence number of `t`.
fn next_seq(seqs: &mut BTreeMap<Topic, u64>, t: Topic) -> u64 {
    let s = seqs.entry(t).or_default();
    let v = *s;
    *s += 1;
    v
}

/// Queues a message, received after its topic's latency.
fn push(pending: &mut Vec<Msg>, seed: u64, topic: Topic, stamp_ns: i64, seq: u64, data: Vec<u8>) {
    pending.push(Msg {
        recv_ns: stamp_ns + latency_ns(topic, seed, seq),
        stamp_ns,
        topic,
        seq,
        data,
    });
}

/// Pose lookup over the recorded states of one batch (uniform STEP spacing).
struct Poses {
    h0: f64,
    states: Vec<State>,
}

impl Poses {
    fn state_at(&self, t: f64) -> State {
        let f = ((t - self.h0) / STEP).max(0.0);
        let i = (f.floor() as usize).min(self.states.len() - 2);
        lerp(&self.states[i], &self.states[i + 1], t)
    }

    /// Position, yaw, roll and pitch of a sensor `fwd` metres ahead of the base at height `z`.
    fn sensor_pose(&self, t: f64, fwd: f64, z: f64) -> ([f64; 3], f64, f64, f64) {
        let s = self.state_at(t);
        (
            [s.x + fwd * s.yaw.cos(), s.y + fwd * s.yaw.sin(), z],
            s.yaw,
            s.roll,
            s.pitch,
        )
    }
}

/// Renders camera frames `frames` and LiDAR data packets `packets`, in parallel.
fn render_batch(
    opts: &SimOptions,
    world: &World,
    clock: &LidarClock,
    poses: &Poses,
    frames: Range<u64>,
    packets: Range<u64>,
) -> (Result<Vec<Frame>, String>, Vec<Packet>) {
    let seed = opts.seed;
    let cam = opts.camera;
    let rig = world.rig;
    let sensor_pose = |t: f64, fwd: f64, z: f64| poses.sensor_pose(t, fwd, z);
    let world_ref = world;
    let people_at = |t: f64| {
        let mut v = Vec::new();
        world_ref.people_at(t, &mut v);
        v
    };
    rayon::join(
        || {
            frames
                .into_par_iter()
                .map_init(Vec::new, |rgb, k| {
                    let t = k as f64 / 30.0;
                    let (p, yaw, _, _) = sensor_pose(t, rig.camera_x, rig.camera_z);
                    let pose = CameraPose {
                        x: p[0],
                        y: p[1],
                        z: p[2],
                        yaw,
                        t,
                        frame: k,
                    };
                    render(world_ref, &cam, &pose, &people_at(t), seed, rgb);
                    let mut jpeg = Vec::with_capacity(64 * 1024);
                    encode_jpeg(rgb, cam.width, cam.height, cam.quality, &mut jpeg).map(|_| {
                        let raw = (opts.raw_image_hz > 0.0).then(|| rgb.clone());
                        (k, jpeg, raw)
                    })
                })
                .collect::<Result<Vec<_>, String>>()
        },
        || {
            packets
                .into_par_iter()
                .map(|k| {
                    let t0 = k as f64 * PACKET_NS * 1e-9;
                    let mut buf = Box::new([0u8; PACKET_LEN]);
                    let want_truth = t0 < opts.truth_seconds;
                    let mut truth = Vec::new();
                    let pose = |t: f64| sensor_pose(t, rig.lidar_x, rig.lidar_z);
                    data_packet(
                        world_ref,
                        clock,
                        k,
                        t0,
                        &pose,
                        &people_at(t0),
                        seed,
                        &mut buf,
                        want_truth.then_some(&mut truth),
                    );
                    (t0, buf, truth)
                })
                .collect::<Vec<_>>()
        },
    )
}

/// Everything that carries over from one simulated second to the next: the driver and the
/// sensors, the messages not yet written, counters and the summary.
struct Drive<'a> {
    opts: &'a SimOptions,
    world: &'a World,
    seed: u64,
    start: i64,
    /// GPS-synchronised LiDAR clock (outdoors).
    gps: bool,
    clock: LidarClock,
    driver: Driver,
    wheel: WheelOdometry,
    vo: VisualOdometry,
    imu: ImuModel,
    /// Recent driver states, for interpolation; trimmed after every second.
    hist: VecDeque<State>,
    step_index: u64,
    seqs: BTreeMap<Topic, u64>,
    /// Messages produced and not yet handed to the writer.
    pending: Vec<Msg>,
    summary: SimSummary,
    region_counts: BTreeMap<String, u64>,
    gt_count: u64,
    enc: Ros1Encoder,
    cam_info: CameraInfo,
    /// LiDAR packets of the scan being collected (cut at 180°).
    scan_buf: Vec<(i64, Box<[u8; PACKET_LEN]>)>,
    last_az: Option<f64>,
    next_vo_frame: u64,
    packet_index: u64,
    frame_index: u64,
}

impl<'a> Drive<'a> {
    /// The LiDAR clock, the driver and the sensors at the route's start.
    fn new(opts: &'a SimOptions, world: &'a World) -> Drive<'a> {
        let seed = opts.seed;
        let start = opts.start_ns;
        // Clocks: GPS-synchronised outdoors; free-running (minutes off, drifting) indoors.
        let mut clock_rng = Rng::new(seed, "lidar-clock");
        let gps = opts.world == WorldKind::Campus;
        let clock = LidarClock {
            start_ns: start,
            device_offset_s: if gps {
                0.0
            } else {
                clock_rng.range(-240.0, 240.0)
            },
            drift_ppm: if gps {
                0.0
            } else {
                clock_rng.range(-25.0, 25.0)
            },
            rate_hz: 10.0,
            azimuth0_deg: clock_rng.range(0.0, 360.0),
        };

        let driver = Driver::new(world.route.clone(), world.driver.clone(), seed);
        let s0 = driver.state();
        let wheel = WheelOdometry::new(seed, &s0);
        let vo = VisualOdometry::new(seed, &s0);
        let imu = ImuModel::new(seed, &s0);
        let mut hist: VecDeque<State> = VecDeque::new();
        hist.push_back(s0);
        let summary = SimSummary {
            world: opts.world.name().into(),
            route: world.route_name.clone(),
            seed,
            seconds: opts.seconds,
            start_ns: start,
            lidar_device_offset_s: clock.device_offset_s,
            lidar_drift_ppm: clock.drift_ppm,
            ..Default::default()
        };
        Drive {
            opts,
            world,
            seed,
            start,
            gps,
            clock,
            driver,
            wheel,
            vo,
            imu,
            hist,
            step_index: 0,
            seqs: BTreeMap::new(),
            pending: Vec::new(),
            summary,
            region_counts: BTreeMap::new(),
            gt_count: 0,
            enc: Ros1Encoder::with_capacity(4096),
            cam_info: camera_info(&opts.camera),
            scan_buf: Vec::new(),
            last_az: None,
            next_vo_frame: 0,
            packet_index: 0,
            frame_index: 0,
        }
    }

    /// Host and true clock (ns) at drive time `t` (s).
    fn ns(&self, t: f64) -> i64 {
        self.start + (t * 1e9).round() as i64
    }

    /// Static transforms, latched, at the start.
    fn static_transforms(&mut self) {
        let start = self.start;
        let tf = |child: &str, x: f64, z: f64, q: [f64; 4]| TransformStamped {
            header: header(start, "base_link", 0),
            child_frame_id: child.into(),
            translation: Vector3 { x, y: 0.0, z },
            rotation: q4(q),
        };
        let r = self.world.rig;
        // Optical frame: z forward, x right, y down.
        let optical = [-0.5, 0.5, -0.5, 0.5];
        let m = TfMessage {
            transforms: vec![
                tf("velodyne", r.lidar_x, r.lidar_z, [0.0, 0.0, 0.0, 1.0]),
                tf("camera_optical", r.camera_x, r.camera_z, optical),
                tf("imu_link", 0.0, 0.2, [0.0, 0.0, 0.0, 1.0]),
            ],
        };
        self.enc.clear();
        encode_tf(&mut self.enc, &m);
        let seq = next_seq(&mut self.seqs, Topic::TfStatic);
        push(
            &mut self.pending,
            self.seed,
            Topic::TfStatic,
            start,
            seq,
            self.enc.buf.clone(),
        );
    }

    /// Steps the driver and the step-rate sensors (IMU, wheel odometry and TF, steering,
    /// ground truth, visual odometry) up to a little past `batch_end`.
    fn step_sensors(&mut self, batch_end: f64, files: &mut DirectOutputs) -> Result<(), SimError> {
        let world = self.world;
        let total = self.opts.seconds;
        while self.driver.state().t < batch_end + 0.05 {
            self.driver.step(world);
            self.step_index += 1;
            let st = self.driver.state();
            let off = world.off_road([st.x, st.y]);
            self.wheel.step(&st, STEP, off);
            self.hist.push_back(st);
            let stamp = self.ns(st.t);
            if st.t >= total + 1e-9 {
                continue;
            }
            self.summary.distance_m += st.v * STEP;
            if self.step_index % 2 == 0 {
                self.imu_message(st, stamp);
            }
            if self.step_index % 4 == 0 {
                self.wheel_messages(stamp, files)?;
            }
            if self.step_index % 10 == 0 {
                self.steering_message(st, stamp, files)?;
            }
            if self.step_index % 20 == 0 {
                self.ground_truth(st, stamp, files)?;
            }
            // Visual odometry at 15 Hz (exact frame times between steps).
            self.visual_odometry(st, files)?;
        }
        Ok(())
    }

    /// The IMU reading (every 2nd step, 100 Hz).
    fn imu_message(&mut self, st: State, stamp: i64) {
        let seed = self.seed;
        let r = self.imu.read(&st);
        let m = Imu {
            header: header(stamp, "imu_link", 0),
            orientation: q4(r.q),
            orientation_covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-2],
            angular_velocity: Vector3 {
                x: r.gyro[0],
                y: r.gyro[1],
                z: r.gyro[2],
            },
            angular_velocity_covariance: [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6],
            linear_acceleration: Vector3 {
                x: r.accel[0],
                y: r.accel[1],
                z: r.accel[2],
            },
            linear_acceleration_covariance: [4e-4, 0.0, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0, 4e-4],
        };
        let seq = next_seq(&mut self.seqs, Topic::Imu);
        let mut m = m;
        m.header.seq = Some(seq as u32);
        self.enc.clear();
        encode_imu(&mut self.enc, &m);
        push(
            &mut self.pending,
            seed,
            Topic::Imu,
            stamp,
            seq,
            self.enc.buf.clone(),
        );
    }

    /// Wheel odometry, its TUM line and the odom → base_link TF (every 4th step, 50 Hz).
    fn wheel_messages(&mut self, stamp: i64, files: &mut DirectOutputs) -> Result<(), SimError> {
        let seed = self.seed;
        let e = self.wheel.estimate();
        let seq = next_seq(&mut self.seqs, Topic::Wheel);
        self.enc.clear();
        encode_odometry(&mut self.enc, &odom_msg(&e, stamp, seq));
        push(
            &mut self.pending,
            seed,
            Topic::Wheel,
            stamp,
            seq,
            self.enc.buf.clone(),
        );
        files
            .tum_wheel
            .line(&tum_line(stamp, e.x, e.y, e.z, quat_rpy(0.0, 0.0, e.yaw)))?;
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: header(stamp, "odom", 0),
                child_frame_id: "base_link".into(),
                translation: Vector3 {
                    x: e.x,
                    y: e.y,
                    z: 0.0,
                },
                rotation: q4(quat_rpy(0.0, 0.0, e.yaw)),
            }],
        };
        let seq = next_seq(&mut self.seqs, Topic::Tf);
        self.enc.clear();
        encode_tf(&mut self.enc, &tf);
        push(
            &mut self.pending,
            seed,
            Topic::Tf,
            stamp,
            seq,
            self.enc.buf.clone(),
        );
        Ok(())
    }

    /// The steering command, its class count and its truth line (every 10th step, 20 Hz).
    fn steering_message(
        &mut self,
        st: State,
        stamp: i64,
        files: &mut DirectOutputs,
    ) -> Result<(), SimError> {
        let seed = self.seed;
        let tw = Twist {
            linear: Vector3 {
                x: st.cmd_v,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: st.cmd_w,
            },
        };
        let seq = next_seq(&mut self.seqs, Topic::Cmd);
        self.enc.clear();
        encode_twist(&mut self.enc, &tw);
        push(
            &mut self.pending,
            seed,
            Topic::Cmd,
            stamp,
            seq,
            self.enc.buf.clone(),
        );
        let class = if st.cmd_w > 0.1 {
            "left"
        } else if st.cmd_w < -0.1 {
            "right"
        } else {
            "straight"
        };
        *self
            .summary
            .steering_balance
            .entry(class.into())
            .or_default() += 1;
        if let Some(t) = files.truth_cmd.as_mut() {
            t.line(&format!(
                "{stamp},{},{:?},{:?}",
                stamp + latency_ns(Topic::Cmd, seed, seq),
                st.cmd_v,
                st.cmd_w
            ))?;
        }
        Ok(())
    }

    /// The ground-truth pose, its TUM line and region count (every 20th step, 10 Hz).
    fn ground_truth(
        &mut self,
        st: State,
        stamp: i64,
        files: &mut DirectOutputs,
    ) -> Result<(), SimError> {
        let world = self.world;
        let seed = self.seed;
        let q = quat_rpy(st.roll, st.pitch, st.yaw);
        let seq = next_seq(&mut self.seqs, Topic::Gt);
        let m = PoseStamped {
            header: header(stamp, "map", seq),
            pose: Pose {
                position: Vector3 {
                    x: st.x,
                    y: st.y,
                    z: st.z,
                },
                orientation: q4(q),
            },
        };
        self.enc.clear();
        encode_pose_stamped(&mut self.enc, &m);
        push(
            &mut self.pending,
            seed,
            Topic::Gt,
            stamp,
            seq,
            self.enc.buf.clone(),
        );
        files.tum_gt.line(&tum_line(stamp, st.x, st.y, st.z, q))?;
        self.gt_count += 1;
        let class = world
            .region_at([st.x, st.y])
            .map(|i| world.regions[i].class.clone())
            .unwrap_or_else(|| "none".into());
        *self.region_counts.entry(class).or_default() += 1;
        Ok(())
    }

    /// Visual odometry frames up to the state `st` (15 Hz, exact frame times between steps).
    fn visual_odometry(&mut self, st: State, files: &mut DirectOutputs) -> Result<(), SimError> {
        let world = self.world;
        let seed = self.seed;
        while (self.next_vo_frame as f64) / 15.0 <= st.t {
            let tv = self.next_vo_frame as f64 / 15.0;
            let n = self.hist.len();
            let sv = if n >= 2 {
                lerp(&self.hist[n - 2], &self.hist[n - 1], tv)
            } else {
                st
            };
            self.vo
                .frame(&sv, world.vo_noise_factor([sv.x, sv.y], sv.yaw));
            let e = self.vo.estimate();
            let stamp = self.ns(tv);
            let seq = next_seq(&mut self.seqs, Topic::Vo);
            self.enc.clear();
            encode_odometry(&mut self.enc, &odom_msg(&e, stamp, seq));
            push(
                &mut self.pending,
                seed,
                Topic::Vo,
                stamp,
                seq,
                self.enc.buf.clone(),
            );
            files
                .tum_vo
                .line(&tum_line(stamp, e.x, e.y, e.z, quat_rpy(0.0, 0.0, e.yaw)))?;
            self.next_vo_frame += 1;
        }
        Ok(())
    }

    /// Pose lookup over the states recorded so far.
    fn poses(&self) -> Poses {
        Poses {
            h0: self.hist[0].t,
            states: self.hist.iter().copied().collect(),
        }
    }

    /// The camera frames and LiDAR packets due before `batch_end`, rendered in parallel.
    fn render(
        &mut self,
        batch_end: f64,
        poses: &Poses,
    ) -> Result<(Vec<Frame>, Vec<Packet>), SimError> {
        let opts = self.opts;
        let first_frame = self.frame_index;
        let mut last_frame = first_frame;
        while !opts.odometry_only && (last_frame as f64) / 30.0 < batch_end {
            last_frame += 1;
        }
        let first_packet = self.packet_index;
        let mut last_packet = first_packet;
        while !opts.odometry_only && (last_packet as f64) * PACKET_NS * 1e-9 < batch_end {
            last_packet += 1;
        }
        let (frames, packets) = render_batch(
            opts,
            self.world,
            &self.clock,
            poses,
            first_frame..last_frame,
            first_packet..last_packet,
        );
        let frames = frames.map_err(SimError::Encode)?;
        self.frame_index = last_frame;
        self.packet_index = last_packet;
        Ok((frames, packets))
    }

    /// Messages from the frames: the JPEG, the camera info, and the raw image when due.
    fn frame_messages(&mut self, frames: Vec<Frame>) {
        let opts = self.opts;
        let total = opts.seconds;
        let cam = opts.camera;
        let seed = self.seed;
        for (k, jpeg, raw) in frames {
            let t = k as f64 / 30.0;
            if t >= total {
                continue;
            }
            let stamp = self.ns(t);
            let seq = next_seq(&mut self.seqs, Topic::Jpeg);
            self.enc.clear();
            encode_compressed_image(
                &mut self.enc,
                &CompressedImage {
                    header: header(stamp, "camera_optical", seq),
                    format: "rgb8; jpeg compressed bgr8".into(),
                    data: &jpeg,
                },
            );
            push(
                &mut self.pending,
                seed,
                Topic::Jpeg,
                stamp,
                seq,
                self.enc.buf.clone(),
            );
            let seq = next_seq(&mut self.seqs, Topic::Info);
            let mut info = self.cam_info.clone();
            info.header = header(stamp, "camera_optical", seq);
            self.enc.clear();
            encode_camera_info(&mut self.enc, &info);
            push(
                &mut self.pending,
                seed,
                Topic::Info,
                stamp,
                seq,
                self.enc.buf.clone(),
            );
            if let Some(rgb) = raw {
                let every = (30.0 / opts.raw_image_hz).round().max(1.0) as u64;
                if k % every == 0 {
                    let seq = next_seq(&mut self.seqs, Topic::Raw);
                    let mut e = Ros1Encoder::with_capacity(rgb.len() + 128);
                    encode_image(
                        &mut e,
                        &Image {
                            header: header(stamp, "camera_optical", seq),
                            height: cam.height,
                            width: cam.width,
                            encoding: "rgb8".into(),
                            is_bigendian: 0,
                            step: cam.width * 3,
                            data: &rgb,
                        },
                    );
                    push(&mut self.pending, seed, Topic::Raw, stamp, seq, e.buf);
                }
            }
        }
    }

    /// LiDAR: pcap records (position packets at the half second among the data packets),
    /// scans cut at 180° (behind the vehicle), truth.
    fn lidar_messages(
        &mut self,
        packets: Vec<Packet>,
        batch_start: f64,
        batch_end: f64,
        poses: &Poses,
        files: &mut DirectOutputs,
    ) -> Result<(), SimError> {
        let total = self.opts.seconds;
        let seed = self.seed;
        let mut pos_due = (batch_start.ceil() as i64).max(0);
        for (t0, buf, truth) in packets {
            if t0 >= total {
                continue;
            }
            // Position packets at the half second, in time order with the data packets.
            while (pos_due as f64) + 0.5 <= t0 && (pos_due as f64) + 0.5 < batch_end {
                let tp = pos_due as f64 + 0.5;
                let s = poses.state_at(tp);
                let (lat, lon) = map_to_wgs84(s.x, s.y);
                let p = position_packet(&self.clock, tp, self.gps, self.ns(tp), lat, lon);
                if let Some(pc) = files.pcap.as_mut() {
                    pc.write(self.ns(tp) + 150_000, 8308, &p)?;
                }
                self.summary.position_packets += 1;
                pos_due += 1;
            }
            let host_ns = self.ns(t0 + PACKET_NS * 1e-9) + 100_000;
            if let Some(pc) = files.pcap.as_mut() {
                pc.write(host_ns, 2368, &buf[..])?;
            }
            self.summary.lidar_packets += 1;
            if let Some(tl) = files.truth_lidar.as_mut() {
                for p in &truth {
                    write_truth(tl, p)?;
                }
            }
            let az_last = u16::from_le_bytes([buf[1100 + 2], buf[1100 + 3]]) as f64 / 100.0;
            self.scan_buf.push((host_ns, buf));
            let cut = 180.0;
            let crossed = self.last_az.is_some_and(|prev| {
                let to_cut = (cut - prev).rem_euclid(360.0);
                let step = (az_last - prev).rem_euclid(360.0);
                to_cut > 0.0 && to_cut <= step
            });
            self.last_az = Some(az_last);
            if crossed {
                flush_scan(&mut self.scan_buf, &mut self.seqs, &mut self.pending, seed);
            }
        }
        if batch_end >= total && !self.scan_buf.is_empty() {
            flush_scan(&mut self.scan_buf, &mut self.seqs, &mut self.pending, seed);
        }
        Ok(())
    }

    /// Everything received before `batch_end` (everything, at the drive's end), in receive
    /// order, counted into the summary: the batch for the writer.
    fn take_received(&mut self, batch_end: f64) -> Vec<Msg> {
        let last = batch_end >= self.opts.seconds;
        self.pending.sort_by_key(|m| (m.recv_ns, m.topic, m.seq));
        let cutoff = self.ns(batch_end);
        let keep_from = if last {
            self.pending.len()
        } else {
            self.pending.partition_point(|m| m.recv_ns < cutoff)
        };
        let batch: Vec<Msg> = self.pending.drain(..keep_from).collect();
        for m in &batch {
            *self
                .summary
                .messages
                .entry(m.topic.name().to_string())
                .or_default() += 1;
        }
        batch
    }

    /// Keeps a little history for interpolation at the next batch's start.
    fn trim_history(&mut self, batch_end: f64) {
        while self.hist.len() > 2 && self.hist[1].t < batch_end - 0.1 {
            self.hist.pop_front();
        }
    }

    /// The summary, with laps and (campus) the share of ground-truth poses per region.
    fn finish(self) -> SimSummary {
        let mut summary = self.summary;
        summary.laps = self.driver.laps;
        for (k, v) in self.region_counts {
            if self.world.kind == WorldKind::Campus {
                summary
                    .region_share
                    .insert(k, v as f64 / self.gt_count.max(1) as f64);
            }
        }
        summary
    }
}

/// The camera's `sensor_msgs/CameraInfo` (header filled in per frame).
fn camera_info(cam: &CameraModel) -> CameraInfo {
    let fx = cam.fx();
    let (pcx, pcy) = cam.principal();
    CameraInfo {
        header: header(0, "camera_optical", 0),
        height: cam.height,
        width: cam.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, pcx, 0.0, fx, pcy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, pcx, 0.0, 0.0, fx, pcy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
    }
}

fn write_truth(t: &mut TextSink, p: &TruthPoint) -> Result<(), SimError> {
    t.line(&format!(
        "{},{},{},{:.4},{:.6},{:.6}",
        p.packet,
        p.laser,
        ring_of(p.laser as usize),
        p.device_us,
        p.azimuth_deg,
        p.range_m
    ))
}

fn flush_scan(
    scan_buf: &mut Vec<(i64, Box<[u8; PACKET_LEN]>)>,
    seqs: &mut BTreeMap<Topic, u64>,
    pending: &mut Vec<Msg>,
    seed: u64,
) {
    let stamp = scan_buf.last().map(|p| p.0).unwrap_or(0);
    let s = seqs.entry(Topic::Scan).or_default();
    let seq = *s;
    *s += 1;
    let scan = VelodyneScan {
        header: header(stamp, "velodyne", seq),
        packets: scan_buf
            .iter()
            .map(|(t, d)| VelodynePacket {
                stamp_ns: *t,
                data: &d[..],
            })
            .collect(),
    };
    let mut e = Ros1Encoder::with_capacity(scan_buf.len() * 1214 + 64);
    encode_velodyne_scan(&mut e, &scan);
    pending.push(Msg {
        recv_ns: stamp + latency_ns(Topic::Scan, seed, seq),
        stamp_ns: stamp,
        topic: Topic::Scan,
        seq,
        data: e.buf,
    });
    scan_buf.clear();
}

fn write_geojson(out: &Path, world: &World) -> Result<PathBuf, SimError> {
    // RFC 7946 coordinates (WGS84 lon, lat), so GIS tools place the regions; the map-frame
    // metres that /gt/pose and gt.tum use ride along in the properties.
    let wgs = |pts: &[[f64; 2]]| -> Vec<[f64; 2]> {
        pts.iter()
            .map(|p| {
                let (lat, lon) = map_to_wgs84(p[0], p[1]);
                [lon, lat]
            })
            .collect()
    };
    let closed = |pts: &[[f64; 2]]| {
        let mut v = pts.to_vec();
        v.push(pts[0]);
        v
    };
    let mut features = Vec::new();
    for r in &world.regions {
        let ring = closed(&r.polygon);
        features.push(serde_json::json!({
            "type": "Feature",
            "properties": {"class": r.class, "map_polygon": ring},
            "geometry": {"type": "Polygon", "coordinates": [wgs(&ring)]},
        }));
    }
    let line = closed(world.route.points());
    features.push(serde_json::json!({
        "type": "Feature",
        "properties": {"route": world.route_name, "map_line": line},
        "geometry": {"type": "LineString", "coordinates": wgs(&line)},
    }));
    let (lat0, lon0) = ORIGIN_LAT_LON;
    let doc = serde_json::json!({
        "type": "FeatureCollection",
        "ugvdata:map_origin": {"lat": lat0, "lon": lon0},
        "ugvdata:projection": "geometry is WGS84 (lon, lat); properties.map_polygon / map_line are the same shapes in the drive's map frame (x east, y north, metres; the frame of /gt/pose and gt.tum): lat = lat0 + y/111320, lon = lon0 + x/(111320 cos lat0)",
        "features": features,
    });
    let mut t = TextSink::open(out, "regions.geojson", "")?;
    t.line(&serde_json::to_string_pretty(&doc).expect("JSON of plain values"))?;
    t.finish()
}
