//! Clocks: the device's µs-past-the-hour counter resolved against host time, offset and drift
//! statistics, and position packets (NMEA `$GPRMC` plus PPS status).
//!
//! The device counter says nothing about which hour it is. [`ClockResolver`] takes the hour
//! nearest to the packet's host time (pcap capture time or message stamp): correct while
//! host and device clocks differ by less than 30 minutes, and across the top-of-hour rollover
//! by construction. Without a host time it follows continuity from the previous packet
//! (first packet: the hour starting at the Unix epoch), so raw payload dumps still get
//! monotonic times — µs past an unknown hour.

use crate::lidar::error::{LidarError, Result};

/// One hour in ns.
pub const HOUR_NS: i64 = 3_600_000_000_000;

/// Device time (ns since epoch) for `device_us` past the hour nearest to `reference_ns`.
pub fn resolve_nearest_hour(device_us: u32, reference_ns: i64) -> i64 {
    let dev_ns = device_us as i64 * 1000;
    let hour_start = (reference_ns - dev_ns + HOUR_NS / 2).div_euclid(HOUR_NS) * HOUR_NS;
    hour_start + dev_ns
}

/// Resolves device times packet by packet.
#[derive(Debug, Clone, Default)]
pub struct ClockResolver {
    last_device_ns: Option<i64>,
}

impl ClockResolver {
    /// A resolver with no history.
    pub fn new() -> Self {
        Self::default()
    }

    /// Device time of a packet, ns since epoch: against `host_ns` when given, else against
    /// the previous packet's device time.
    pub fn resolve(&mut self, device_us: u32, host_ns: Option<i64>) -> i64 {
        let reference = host_ns
            .or(self.last_device_ns)
            .unwrap_or(device_us as i64 * 1000);
        let t = resolve_nearest_hour(device_us, reference);
        self.last_device_ns = Some(t);
        t
    }
}

/// Streaming host − device offset statistics for one drive.
#[derive(Debug, Clone, Default)]
pub struct ClockStats {
    n: u64,
    first: Option<(i64, i64)>,
    last: (i64, i64),
    min: i64,
    max: i64,
    // Sums for the least-squares slope of offset over device time, centred on the first
    // sample so f64 keeps its precision over long drives.
    s_t: f64,
    s_o: f64,
    s_tt: f64,
    s_to: f64,
}

/// What [`ClockStats`] found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClockSummary {
    /// Samples.
    pub samples: u64,
    /// Mean host − device offset, ns.
    pub mean_offset_ns: f64,
    /// Smallest offset, ns.
    pub min_offset_ns: i64,
    /// Largest offset, ns.
    pub max_offset_ns: i64,
    /// Offset at the first sample, ns.
    pub first_offset_ns: i64,
    /// Offset at the last sample, ns.
    pub last_offset_ns: i64,
    /// Least-squares slope of the offset over device time: host clock rate minus device
    /// clock rate, parts per million (0 with fewer than two samples).
    pub drift_ppm: f64,
    /// Device time span covered, s.
    pub span_s: f64,
}

impl ClockStats {
    /// No samples yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one packet's host and resolved device time.
    pub fn push(&mut self, host_ns: i64, device_ns: i64) {
        let off = host_ns - device_ns;
        let (t0, o0) = *self.first.get_or_insert((device_ns, off));
        if self.n == 0 {
            self.min = off;
            self.max = off;
        }
        self.n += 1;
        self.last = (device_ns, off);
        self.min = self.min.min(off);
        self.max = self.max.max(off);
        let t = (device_ns - t0) as f64 * 1e-9;
        let o = (off - o0) as f64;
        self.s_t += t;
        self.s_o += o;
        self.s_tt += t * t;
        self.s_to += t * o;
    }

    /// Number of samples.
    pub fn samples(&self) -> u64 {
        self.n
    }

    /// Summary, `None` before the first sample.
    pub fn summary(&self) -> Option<ClockSummary> {
        let (t0, o0) = self.first?;
        let n = self.n as f64;
        let denom = n * self.s_tt - self.s_t * self.s_t;
        // ns of offset per s of device time = ppb; /1000 → ppm.
        let slope = if self.n >= 2 && denom > 1e-12 {
            (n * self.s_to - self.s_t * self.s_o) / denom / 1000.0
        } else {
            0.0
        };
        Some(ClockSummary {
            samples: self.n,
            mean_offset_ns: o0 as f64 + self.s_o / n,
            min_offset_ns: self.min,
            max_offset_ns: self.max,
            first_offset_ns: o0,
            last_offset_ns: self.last.1,
            drift_ppm: slope,
            span_s: (self.last.0 - t0) as f64 * 1e-9,
        })
    }
}

/// Size of a position (telemetry) packet.
pub const POSITION_PACKET_LEN: usize = 512;

/// PPS status byte of a position packet (byte 202).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PpsStatus {
    /// 0: no PPS signal.
    Absent,
    /// 1: synchronizing to PPS.
    Synchronizing,
    /// 2: PPS locked.
    Locked,
    /// 3: error.
    Error,
    /// Anything else.
    Unknown(u8),
}

/// A decoded `$GPRMC` sentence.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Gprmc {
    /// UTC time of day, s (with fraction).
    pub utc_time_s: f64,
    /// `A` = valid fix, `V` = warning.
    pub valid: bool,
    /// Latitude, degrees north.
    pub latitude_deg: Option<f64>,
    /// Longitude, degrees east.
    pub longitude_deg: Option<f64>,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
    /// Course over ground, degrees true.
    pub course_deg: Option<f64>,
    /// Date as (year, month, day).
    pub date: Option<(i32, u32, u32)>,
    /// Date and time as ns since the Unix epoch, when both are present.
    pub unix_ns: Option<i64>,
    /// True when the `*hh` checksum was present and matched.
    pub checksum_ok: bool,
}

/// A decoded position packet.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PositionPacket {
    /// µs past the hour, device clock (bytes 198..202).
    pub device_time_us: u32,
    /// PPS status (byte 202).
    pub pps: PpsStatus,
    /// The NMEA sentence (from byte 206 up to the first NUL or line end), if any.
    pub nmea: Option<String>,
    /// The sentence decoded, when it is a `$GPRMC`/`$GNRMC`.
    pub gprmc: Option<Gprmc>,
}

/// Decodes a 512-byte position packet (VLP-16/HDL-32E/VLP-32C layout).
pub fn parse_position_packet(bytes: &[u8]) -> Result<PositionPacket> {
    if bytes.len() != POSITION_PACKET_LEN {
        return Err(LidarError::PositionPacket {
            what: format!("{} bytes, expected {POSITION_PACKET_LEN}", bytes.len()),
        });
    }
    let device_time_us = u32::from_le_bytes([bytes[198], bytes[199], bytes[200], bytes[201]]);
    if device_time_us >= 3_600_000_000 {
        return Err(LidarError::PositionPacket {
            what: format!(
                "device time {device_time_us} µs at byte 198 is not within an hour, expected < 3600000000"
            ),
        });
    }
    let pps = match bytes[202] {
        0 => PpsStatus::Absent,
        1 => PpsStatus::Synchronizing,
        2 => PpsStatus::Locked,
        3 => PpsStatus::Error,
        b => PpsStatus::Unknown(b),
    };
    let tail = &bytes[206..];
    let end = tail
        .iter()
        .position(|&b| b == 0 || b == b'\r' || b == b'\n')
        .unwrap_or(tail.len());
    let text = &tail[..end];
    let nmea = if text.first() == Some(&b'$') {
        Some(String::from_utf8_lossy(text).into_owned())
    } else {
        None
    };
    let gprmc = match &nmea {
        Some(s) if s.len() > 6 && &s[3..6] == "RMC" => Some(parse_gprmc(s)?),
        _ => None,
    };
    Ok(PositionPacket {
        device_time_us,
        pps,
        nmea,
        gprmc,
    })
}

fn days_from_civil(y: i32, m: u32, d: u32) -> i64 {
    // Howard Hinnant's algorithm: exact for the proleptic Gregorian calendar.
    let y = if m <= 2 { y - 1 } else { y } as i64;
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Decodes `$GPRMC,hhmmss.ss,A,llll.ll,a,yyyyy.yy,a,x.x,x.x,ddmmyy,x.x,a[,m]*hh`.
pub fn parse_gprmc(sentence: &str) -> Result<Gprmc> {
    let err = |what: String| LidarError::Nmea { what };
    let s = sentence.trim_end();
    let (body, checksum_ok) = match s.rfind('*') {
        Some(star) => {
            let want =
                u8::from_str_radix(s.get(star + 1..).unwrap_or("").trim(), 16).map_err(|_| {
                    err(format!(
                        "checksum {:?} is not two hex digits",
                        &s[star + 1..]
                    ))
                })?;
            let body = &s[1..star];
            let got = body.bytes().fold(0u8, |a, b| a ^ b);
            (body, got == want)
        }
        None => (s.get(1..).unwrap_or(""), false),
    };
    let f: Vec<&str> = body.split(',').collect();
    if f.len() < 10 || !f[0].ends_with("RMC") {
        return Err(err(format!(
            "{s:?} is not an RMC sentence with at least 10 fields"
        )));
    }
    let num = |i: usize, what: &str| -> Result<Option<f64>> {
        if f[i].is_empty() {
            return Ok(None);
        }
        f[i].parse::<f64>().map(Some).map_err(|_| {
            err(format!(
                "field {i} ({what}) is {:?}, expected a number",
                f[i]
            ))
        })
    };
    let hms = num(1, "time hhmmss")?.ok_or_else(|| err("field 1 (time) is empty".into()))?;
    let (hh, mm) = ((hms / 10000.0).floor(), ((hms / 100.0) % 100.0).floor());
    let ss = hms - hh * 10000.0 - mm * 100.0;
    if hh >= 24.0 || mm >= 60.0 || ss >= 61.0 {
        return Err(err(format!("field 1 (time) {:?} is not hhmmss", f[1])));
    }
    let utc_time_s = hh * 3600.0 + mm * 60.0 + ss;
    let coord = |i: usize, hemi: usize| -> Result<Option<f64>> {
        let Some(v) = num(i, "coordinate")? else {
            return Ok(None);
        };
        // ddmm.mmmm / dddmm.mmmm: the last two integer digits and the fraction are minutes.
        let deg = (v / 100.0).floor();
        let minutes = v - deg * 100.0;
        let mut out = deg + minutes / 60.0;
        match f[hemi] {
            "N" | "E" => {}
            "S" | "W" => out = -out,
            h => {
                return Err(err(format!(
                    "field {hemi} (hemisphere) is {h:?}, expected N/S/E/W"
                )))
            }
        }
        Ok(Some(out))
    };
    let date = if f[9].len() == 6 && f[9].bytes().all(|b| b.is_ascii_digit()) {
        let d: u32 = f[9][0..2].parse().unwrap_or(0);
        let m: u32 = f[9][2..4].parse().unwrap_or(0);
        let y: i32 = f[9][4..6].parse().unwrap_or(0);
        // Two-digit years: 80..99 → 19xx (GPS started in 1980), else 20xx.
        let y = if y >= 80 { 1900 + y } else { 2000 + y };
        if !(1..=12).contains(&m) || !(1..=31).contains(&d) {
            return Err(err(format!(
                "field 9 (date ddmmyy) {:?} is not a date",
                f[9]
            )));
        }
        Some((y, m, d))
    } else if f[9].is_empty() {
        None
    } else {
        return Err(err(format!(
            "field 9 (date ddmmyy) {:?} is not ddmmyy",
            f[9]
        )));
    };
    let unix_ns = date.map(|(y, m, d)| {
        days_from_civil(y, m, d) * 86_400_000_000_000 + (utc_time_s * 1e9).round() as i64
    });
    Ok(Gprmc {
        utc_time_s,
        valid: f[2] == "A",
        latitude_deg: coord(3, 4)?,
        longitude_deg: coord(5, 6)?,
        speed_knots: num(7, "speed")?,
        course_deg: num(8, "course")?,
        date,
        unix_ns,
        checksum_ok,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_hour_and_rollover() {
        let h = 1_714_564_800_000_000_000i64; // 2024-05-01T12:00:00Z, a top of the hour
                                              // Host just after the hour, device just before it (device 50 ms behind).
        let t = resolve_nearest_hour(3_599_990_000, h + 40_000_000);
        assert_eq!(t, h - 10_000_000);
        // Host just before, device just after (device ahead).
        let t = resolve_nearest_hour(5_000, h - 1_000_000);
        assert_eq!(t, h + 5_000_000);
        let mut r = ClockResolver::new();
        assert_eq!(r.resolve(3_599_999_000, None), 3_599_999_000_000);
        assert_eq!(r.resolve(1_000, None), HOUR_NS + 1_000_000);
    }

    #[test]
    fn drift() {
        let mut s = ClockStats::new();
        // Host runs 10 ppm fast: offset grows 10 µs per s.
        for i in 0..100i64 {
            let dev = 1_000_000_000_000 + i * 100_000_000;
            s.push(dev + 5_000_000 + i * 1_000, dev);
        }
        let sum = s.summary().unwrap();
        assert!((sum.drift_ppm - 10.0).abs() < 1e-6, "{sum:?}");
        assert_eq!(sum.first_offset_ns, 5_000_000);
        assert_eq!(sum.max_offset_ns, 5_099_000);
    }

    #[test]
    fn gprmc() {
        let g = parse_gprmc(
            "$GPRMC,081721.00,A,4950.1438294,N,02400.7076132,E,0.226,281.5,200521,0.0,E,A*3D",
        )
        .unwrap();
        assert!(g.valid && g.checksum_ok);
        assert!((g.latitude_deg.unwrap() - (49.0 + 50.1438294 / 60.0)).abs() < 1e-12);
        assert!((g.longitude_deg.unwrap() - (24.0 + 0.7076132 / 60.0)).abs() < 1e-12);
        assert_eq!(g.date, Some((2021, 5, 20)));
        // 2021-05-20T08:17:21Z
        assert_eq!(g.unix_ns, Some(1_621_498_641_000_000_000));
        let g =
            parse_gprmc("$GPRMC,214616,A,3708.3443,N,12139.4299,W,009.7,040.6,111212,013.8,E,D*0E")
                .unwrap();
        assert!(g.checksum_ok);
        assert!(g.longitude_deg.unwrap() < -121.0);
        assert!(parse_gprmc("$GPGGA,1,2").is_err());
        assert!(parse_gprmc("$GPRMC,99x,A,,,,,,,,,").is_err());
    }

    #[test]
    fn position_packet() {
        let mut p = vec![0u8; 512];
        p[198..202].copy_from_slice(&1_041_277_229u32.to_le_bytes());
        p[202] = 2;
        let s =
            b"$GPRMC,081721.00,A,4950.1438294,N,02400.7076132,E,0.226,281.5,200521,0.0,E,A*3D\r\n";
        p[206..206 + s.len()].copy_from_slice(s);
        let pp = parse_position_packet(&p).unwrap();
        assert_eq!(pp.pps, PpsStatus::Locked);
        assert!(pp.gprmc.unwrap().valid);
        let empty = parse_position_packet(&[0u8; 512]).unwrap();
        assert_eq!(empty.nmea, None);
        assert!(parse_position_packet(&[0u8; 511]).is_err());
    }
}
