//! A tiny serializer for hand-built test messages (ROS1 and CDR, both endiannesses).

/// Writes primitives the way the decoder expects to read them.
pub(crate) struct Writer {
    pub buf: Vec<u8>,
    cdr: bool,
    big: bool,
}

impl Writer {
    pub fn ros1() -> Writer {
        Writer {
            buf: Vec::new(),
            cdr: false,
            big: false,
        }
    }

    pub fn cdr(big: bool) -> Writer {
        Writer {
            buf: vec![0, if big { 0 } else { 1 }, 0, 0],
            cdr: true,
            big,
        }
    }

    fn align(&mut self, n: usize) {
        if self.cdr {
            while (self.buf.len() - 4) % n != 0 {
                self.buf.push(0);
            }
        }
    }

    fn raw<const N: usize>(&mut self, le: [u8; N], be: [u8; N]) -> &mut Self {
        self.align(N);
        self.buf.extend_from_slice(if self.big { &be } else { &le });
        self
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn i16(&mut self, v: i16) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn raw_u64(&mut self, v: u64) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn i64(&mut self, v: i64) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.raw(v.to_le_bytes(), v.to_be_bytes())
    }
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        for x in v {
            self.f64(*x);
        }
        self
    }
    pub fn string(&mut self, s: &str) -> &mut Self {
        if self.cdr {
            self.u32(s.len() as u32 + 1);
            self.buf.extend_from_slice(s.as_bytes());
            self.buf.push(0);
        } else {
            self.u32(s.len() as u32);
            self.buf.extend_from_slice(s.as_bytes());
        }
        self
    }
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
        self
    }
    /// A time (ROS1 u32 sec, CDR i32 sec).
    pub fn time(&mut self, sec: i64, nsec: u32) -> &mut Self {
        if self.cdr {
            self.i32(sec as i32);
        } else {
            self.u32(sec as u32);
        }
        self.u32(nsec)
    }
    /// A std_msgs/Header of either flavor.
    pub fn header(&mut self, seq: u32, sec: i64, nsec: u32, frame: &str) -> &mut Self {
        if !self.cdr {
            self.u32(seq);
        }
        self.time(sec, nsec).string(frame)
    }
    pub fn done(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.buf)
    }
}

/// The three wire flavors, for tests that run over each.
pub(crate) fn flavors() -> [(crate::types::Encoding, fn() -> Writer); 3] {
    use crate::types::Encoding;
    [
        (Encoding::Ros1, Writer::ros1 as fn() -> Writer),
        (Encoding::Cdr, || Writer::cdr(false)),
        (Encoding::Cdr, || Writer::cdr(true)),
    ]
}
