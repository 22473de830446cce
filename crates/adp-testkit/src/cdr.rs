//! ROS 2 messages as CDR bytes: an encoder with ROS 2's alignment rules (XCDR1, relative to
//! the 4-byte encapsulation header) and the messages the tests and benchmarks write.

/// A CDR encoder with the alignment rules of ROS 2 (XCDR1).
pub struct Cdr {
    buf: Vec<u8>,
    be: bool,
}

impl Cdr {
    /// An empty message (the encapsulation header only).
    pub fn new(big_endian: bool) -> Self {
        Cdr {
            buf: vec![0, if big_endian { 0 } else { 1 }, 0, 0],
            be: big_endian,
        }
    }

    pub fn align(&mut self, n: usize) {
        while (self.buf.len() - 4) % n != 0 {
            self.buf.push(0);
        }
    }

    fn put<const N: usize>(&mut self, le: [u8; N], be: [u8; N]) {
        self.align(N);
        self.buf.extend_from_slice(if self.be { &be } else { &le });
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    pub fn i8(&mut self, v: i8) -> &mut Self {
        self.buf.push(v as u8);
        self
    }
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn i16(&mut self, v: i16) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn i64(&mut self, v: i64) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        self
    }
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }
    pub fn f64_seq(&mut self, v: &[f64]) -> &mut Self {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
        self
    }
    pub fn f32_seq(&mut self, v: &[f32]) -> &mut Self {
        self.u32(v.len() as u32);
        for &x in v {
            self.f32(x);
        }
        self
    }
    pub fn bytes(&self) -> Vec<u8> {
        self.buf.clone()
    }
}

/// A `MultiArrayLayout` followed by the data, as `std_msgs/msg/Float64MultiArray`.
pub fn float64_multiarray(
    be: bool,
    dims: &[(&str, u32, u32)],
    data_offset: u32,
    data: &[f64],
) -> Vec<u8> {
    let mut c = Cdr::new(be);
    c.u32(dims.len() as u32);
    for (label, size, stride) in dims {
        c.string(label).u32(*size).u32(*stride);
    }
    c.u32(data_offset);
    c.f64_seq(data);
    c.bytes()
}

/// The same as `std_msgs/msg/Float32MultiArray`.
pub fn float32_multiarray(
    be: bool,
    dims: &[(&str, u32, u32)],
    data_offset: u32,
    data: &[f32],
) -> Vec<u8> {
    let mut c = Cdr::new(be);
    c.u32(dims.len() as u32);
    for (label, size, stride) in dims {
        c.string(label).u32(*size).u32(*stride);
    }
    c.u32(data_offset);
    c.f32_seq(data);
    c.bytes()
}

/// `geometry_msgs/msg/PoseStamped`.
pub fn pose_stamped(
    be: bool,
    sec: i32,
    nanosec: u32,
    frame_id: &str,
    p: [f64; 3],
    q: [f64; 4],
) -> Vec<u8> {
    let mut c = Cdr::new(be);
    c.i32(sec).u32(nanosec).string(frame_id);
    for v in p.into_iter().chain(q) {
        c.f64(v);
    }
    c.bytes()
}

/// `geometry_msgs/msg/Pose`.
pub fn pose(be: bool, p: [f64; 3], q: [f64; 4]) -> Vec<u8> {
    let mut c = Cdr::new(be);
    for v in p.into_iter().chain(q) {
        c.f64(v);
    }
    c.bytes()
}
