//! ROS 2 on the same bus: the IMU stream as `sensor_msgs/msg/Imu`, in the form a ROS 2
//! node running `rmw_zenoh` reads with no bridge. The key of a topic, the liveliness
//! tokens of its node and publisher and the attachment of each message follow
//! `rmw_zenoh`'s design document; the payload is the message in CDR (little-endian,
//! XCDR1 encapsulation), as every ROS 2 middleware serialises it.
//!
//! | what | form |
//! |---|---|
//! | data key | `<domain_id>/<topic without its leading />/sensor_msgs::msg::dds_::Imu_/<type hash>` |
//! | node token | `@ros2_lv/<domain_id>/<zid>/0/0/NN/%/%/<node>` |
//! | publisher token | `@ros2_lv/<domain_id>/<zid>/0/10/MP/%/%/<node>/<topic, / as %>/sensor_msgs::msg::dds_::Imu_/<type hash>/<qos>` |
//! | attachment | sequence number (i64 LE), source time (ns since the Unix epoch, i64 LE), GID length (1 byte: 16), GID (16 bytes) |
//!
//! A ROS 2 navigator's output comes the other way: `nav_msgs/msg/Odometry` on
//! `<domain_id>/<topic>/nav_msgs::msg::dds_::Odometry_/<type hash>`, decoded here by a
//! bounded reader ([`Odometry::from_cdr`]: a hostile length never drives an allocation).

use serde::{Deserialize, Serialize};

/// The DDS type name of `sensor_msgs/msg/Imu`.
pub const IMU_TYPE_NAME: &str = "sensor_msgs::msg::dds_::Imu_";
/// The type hash (REP-2016, `RIHS01`) of `sensor_msgs/msg/Imu` as ROS 2 Jazzy defines
/// it (the tests compute it independently with the `rosbags` type store).
pub const IMU_TYPE_HASH: &str =
    "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b";
/// The DDS type name of `nav_msgs/msg/Odometry`.
pub const ODOMETRY_TYPE_NAME: &str = "nav_msgs::msg::dds_::Odometry_";
/// The type hash of `nav_msgs/msg/Odometry` as ROS 2 Jazzy defines it (checked against
/// `rosbags`' in the tests).
pub const ODOMETRY_TYPE_HASH: &str =
    "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0";
/// The longest `Odometry` message accepted (bytes): its fixed part is 4 + 8 + 8 + 8 ×
/// (7 + 36 + 6 + 36) = 708 bytes plus the two frame names.
pub const MAX_ODOMETRY_BYTES: usize = 4096;
/// The longest frame name accepted in a message (bytes, its NUL included).
pub const MAX_FRAME_ID_BYTES: usize = 256;
/// The QoS of our publisher in `rmw_zenoh`'s compact form: reliable, volatile, keep
/// last 10 (the defaults but the depth), no deadline, lifespan or liveliness lease.
pub const PUBLISHER_QOS: &str = "::,10:,:,:,,";
/// The length of a publisher's GID in the attachment.
pub const GID_LEN: usize = 16;
/// The attachment's length.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;

/// A rejected ROS 2 name or attachment.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Ros2Error {
    #[error(
        "{what} = {value:?}: a ROS 2 name is tokens of letters, digits and '_' (not starting with a digit) separated by single '/'"
    )]
    Name { what: &'static str, value: String },
    #[error("ROS_DOMAIN_ID = {0}: must be 0..=232")]
    Domain(u32),
    #[error("ROS_DOMAIN_ID = {0:?}: not a number 0..=232")]
    DomainEnv(String),
    #[error(
        "attachment of {0} bytes: must be {ATTACHMENT_LEN} (sequence, time, GID length 16, GID)"
    )]
    Attachment(usize),
    #[error("{what}: {why}")]
    Cdr { what: &'static str, why: String },
}

fn cdr_err(what: &'static str, why: impl Into<String>) -> Ros2Error {
    Ros2Error::Cdr {
        what,
        why: why.into(),
    }
}

/// Where a ROS 2 publisher of ours appears: its domain, its topic (fully qualified,
/// e.g. `/sinsbench/imu`) and its node's name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ros2Topic {
    domain_id: u32,
    topic: String,
    node: String,
}

fn check_tokens(what: &'static str, s: &str) -> Result<(), Ros2Error> {
    let ok = !s.is_empty()
        && s.split('/').all(|t| {
            !t.is_empty()
                && !t.starts_with(|c: char| c.is_ascii_digit())
                && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        });
    if ok {
        Ok(())
    } else {
        Err(Ros2Error::Name {
            what,
            value: s.to_string(),
        })
    }
}

impl Ros2Topic {
    /// `topic` fully qualified (a leading `/`; one is added if missing).
    pub fn new(domain_id: u32, topic: &str, node: &str) -> Result<Self, Ros2Error> {
        // ROS 2's limit for DDS domain ids.
        if domain_id > 232 {
            return Err(Ros2Error::Domain(domain_id));
        }
        let bare = topic.strip_prefix('/').unwrap_or(topic);
        check_tokens("topic", bare)?;
        if node.contains('/') {
            return Err(Ros2Error::Name {
                what: "node",
                value: node.to_string(),
            });
        }
        check_tokens("node", node)?;
        Ok(Self {
            domain_id,
            topic: format!("/{bare}"),
            node: node.to_string(),
        })
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub fn domain_id(&self) -> u32 {
        self.domain_id
    }

    /// The data key of `type_name` with `type_hash` on this topic.
    pub fn data_key(&self, type_name: &str, type_hash: &str) -> String {
        format!(
            "{}/{}/{type_name}/{type_hash}",
            self.domain_id,
            &self.topic[1..]
        )
    }

    /// What a subscriber to this topic's `nav_msgs/msg/Odometry` declares: any type
    /// hash, so that a publisher of another version of the type is heard and refused
    /// by name ([`check_odometry_key`]) rather than never seen.
    pub fn odometry_subscription(&self) -> String {
        self.data_key(ODOMETRY_TYPE_NAME, "*")
    }

    /// The data key of the IMU topic.
    pub fn imu_key(&self) -> String {
        self.data_key(IMU_TYPE_NAME, IMU_TYPE_HASH)
    }

    /// The node's liveliness token for the session `zid`.
    pub fn node_token(&self, zid: &str) -> String {
        format!("@ros2_lv/{}/{zid}/0/0/NN/%/%/{}", self.domain_id, self.node)
    }

    /// The IMU publisher's liveliness token for the session `zid`.
    pub fn imu_publisher_token(&self, zid: &str) -> String {
        format!(
            "@ros2_lv/{}/{zid}/0/10/MP/%/%/{}/{}/{IMU_TYPE_NAME}/{IMU_TYPE_HASH}/{PUBLISHER_QOS}",
            self.domain_id,
            self.node,
            self.topic.replace('/', "%")
        )
    }
}

/// The ROS 2 domain: the flag's when given, else `ROS_DOMAIN_ID`'s (`env`, as ROS 2
/// reads it: blank is unset), else 0; checked against ROS 2's limit.
pub fn resolve_domain_id(flag: Option<u32>, env: Option<&str>) -> Result<u32, Ros2Error> {
    let d = match (flag, env.map(str::trim)) {
        (Some(d), _) => d,
        (None, Some(v)) if !v.is_empty() => {
            v.parse().map_err(|_| Ros2Error::DomainEnv(v.to_string()))?
        }
        _ => 0,
    };
    if d > 232 {
        return Err(Ros2Error::Domain(d));
    }
    Ok(d)
}

/// Checks that a message heard on [`Ros2Topic::odometry_subscription`] carries the
/// type hash we decode.
pub fn check_odometry_key(key: &str) -> Result<(), Ros2Error> {
    match key.rsplit_once('/') {
        Some((_, h)) if h == ODOMETRY_TYPE_HASH => Ok(()),
        Some((_, h)) => Err(cdr_err(
            "type hash",
            format!(
                "{h:?}: this evaluator decodes nav_msgs/msg/Odometry {ODOMETRY_TYPE_HASH} (ROS 2 Jazzy and later)"
            ),
        )),
        None => Err(cdr_err("key", format!("{key:?} has no type hash"))),
    }
}

/// The attachment of one message.
pub fn attachment(sequence: i64, source_time_ns: i64, gid: &[u8; GID_LEN]) -> Vec<u8> {
    let mut a = Vec::with_capacity(ATTACHMENT_LEN);
    a.extend_from_slice(&sequence.to_le_bytes());
    a.extend_from_slice(&source_time_ns.to_le_bytes());
    a.push(GID_LEN as u8);
    a.extend_from_slice(gid);
    a
}

/// An attachment's sequence number, source time and GID.
pub fn parse_attachment(a: &[u8]) -> Result<(i64, i64, [u8; GID_LEN]), Ros2Error> {
    if a.len() != ATTACHMENT_LEN || a[16] as usize != GID_LEN {
        return Err(Ros2Error::Attachment(a.len()));
    }
    let i64_at = |i: usize| i64::from_le_bytes(a[i..i + 8].try_into().expect("8 bytes"));
    let mut gid = [0; GID_LEN];
    gid.copy_from_slice(&a[17..]);
    Ok((i64_at(0), i64_at(8), gid))
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the epoch (negative or past 2038: clamped, as ROS does not
    /// represent them).
    pub fn from_ns(ns: i64) -> Self {
        let ns = ns.max(0);
        let sec = (ns / 1_000_000_000).min(i64::from(i32::MAX));
        Self {
            sec: sec as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `sensor_msgs/msg/Imu`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    pub header: Header,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}

impl Imu {
    /// The message in CDR, little-endian, with its encapsulation header.
    pub fn to_cdr(&self) -> Vec<u8> {
        cdr::serialize::<_, _, cdr::CdrLe>(self, cdr::Infinite)
            .expect("a fixed-size message with one short string always serialises")
    }

    /// A message from CDR (either endianness). Test-only: the `cdr` crate allocates a
    /// string's announced length before it checks it against the input, so bytes from
    /// the wire go through a bounded reader instead (as [`Odometry::from_cdr`]).
    #[cfg(test)]
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, String> {
        cdr::deserialize(bytes).map_err(|e| e.to_string())
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `nav_msgs/msg/Odometry`: the pose in `header.frame_id`, the twist in
/// `child_frame_id` (ROS's convention for this message).
#[derive(Clone, Debug, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: Pose,
    pub pose_covariance: [f64; 36],
    pub twist_linear: Vector3,
    pub twist_angular: Vector3,
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Self {
            header: Header::default(),
            child_frame_id: String::new(),
            pose: Pose::default(),
            pose_covariance: [0.0; 36],
            twist_linear: Vector3::default(),
            twist_angular: Vector3::default(),
            twist_covariance: [0.0; 36],
        }
    }
}

/// A bounded reader of CDR (XCDR1): alignment counted from the end of the 4-byte
/// encapsulation header, every length checked against the bytes left before use.
struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    fn new(bytes: &'a [u8]) -> Result<Self, Ros2Error> {
        if bytes.len() > MAX_ODOMETRY_BYTES {
            return Err(cdr_err(
                "message",
                format!("{} bytes: at most {MAX_ODOMETRY_BYTES}", bytes.len()),
            ));
        }
        let (head, body) = bytes
            .split_at_checked(4)
            .ok_or_else(|| cdr_err("encapsulation", "shorter than its 4 bytes"))?;
        let little = match (head[0], head[1]) {
            (0, 0) => false,
            (0, 1) => true,
            _ => {
                return Err(cdr_err(
                    "encapsulation",
                    format!(
                        "{head:02x?}: must be CDR (00 00, big-endian, or 00 01, little-endian)"
                    ),
                ));
            }
        };
        Ok(Self {
            body,
            pos: 0,
            little,
        })
    }

    fn take<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], Ros2Error> {
        // Align to the field's size (1, 4 or 8 here).
        let start = self.pos.next_multiple_of(N.min(8));
        let end = start + N;
        let b = self
            .body
            .get(start..end)
            .ok_or_else(|| cdr_err(what, "the message ends before it"))?;
        self.pos = end;
        Ok(b.try_into().expect("N bytes"))
    }

    fn u32(&mut self, what: &'static str) -> Result<u32, Ros2Error> {
        let b = self.take::<4>(what)?;
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn f64(&mut self, what: &'static str) -> Result<f64, Ros2Error> {
        let b = self.take::<8>(what)?;
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    fn string(&mut self, what: &'static str) -> Result<String, Ros2Error> {
        let len = self.u32(what)? as usize;
        if len == 0 || len > MAX_FRAME_ID_BYTES {
            return Err(cdr_err(
                what,
                format!("length {len}: must be 1..={MAX_FRAME_ID_BYTES} (NUL included)"),
            ));
        }
        let b = self
            .body
            .get(self.pos..self.pos + len)
            .ok_or_else(|| cdr_err(what, format!("length {len}: past the message's end")))?;
        self.pos += len;
        let (text, nul) = b.split_at(len - 1);
        if nul != [0] {
            return Err(cdr_err(what, "not terminated by NUL"));
        }
        String::from_utf8(text.to_vec()).map_err(|_| cdr_err(what, "not UTF-8"))
    }

    fn vector3(&mut self, what: &'static str) -> Result<Vector3, Ros2Error> {
        Ok(Vector3 {
            x: self.f64(what)?,
            y: self.f64(what)?,
            z: self.f64(what)?,
        })
    }

    fn covariance(&mut self, what: &'static str) -> Result<[f64; 36], Ros2Error> {
        let mut c = [0.0; 36];
        for x in &mut c {
            *x = self.f64(what)?;
        }
        Ok(c)
    }
}

/// A CDR writer (little-endian) for the messages we send and the tests' inputs.
struct CdrWriter(Vec<u8>);

impl CdrWriter {
    fn new() -> Self {
        Self(vec![0, 1, 0, 0])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u32(&mut self, x: u32) {
        self.align(4);
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn f64(&mut self, x: f64) {
        self.align(8);
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
}

impl Odometry {
    /// A message from CDR (either endianness), every length bounded
    /// ([`MAX_ODOMETRY_BYTES`], [`MAX_FRAME_ID_BYTES`]); the field that is wrong is
    /// named. Bytes after the message are refused (a different type).
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, Ros2Error> {
        let mut r = CdrReader::new(bytes)?;
        let sec = r.u32("header.stamp.sec")? as i32;
        let nanosec = r.u32("header.stamp.nanosec")?;
        let frame_id = r.string("header.frame_id")?;
        let child_frame_id = r.string("child_frame_id")?;
        let position = r.vector3("pose.pose.position")?;
        let orientation = Quaternion {
            x: r.f64("pose.pose.orientation")?,
            y: r.f64("pose.pose.orientation")?,
            z: r.f64("pose.pose.orientation")?,
            w: r.f64("pose.pose.orientation")?,
        };
        let pose_covariance = r.covariance("pose.covariance")?;
        let twist_linear = r.vector3("twist.twist.linear")?;
        let twist_angular = r.vector3("twist.twist.angular")?;
        let twist_covariance = r.covariance("twist.covariance")?;
        // CDR pads a message to its alignment at most (4 bytes after the last double
        // is never needed: it ends on 8), so anything left is not this type.
        if r.pos != r.body.len() {
            return Err(cdr_err(
                "message",
                format!(
                    "{} bytes after the twist's covariance: not a nav_msgs/msg/Odometry",
                    r.body.len() - r.pos
                ),
            ));
        }
        Ok(Self {
            header: Header {
                stamp: Time { sec, nanosec },
                frame_id,
            },
            child_frame_id,
            pose: Pose {
                position,
                orientation,
            },
            pose_covariance,
            twist_linear,
            twist_angular,
            twist_covariance,
        })
    }

    /// The message in CDR, little-endian, with its encapsulation header.
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.u32(self.header.stamp.sec as u32);
        w.u32(self.header.stamp.nanosec);
        w.string(&self.header.frame_id);
        w.string(&self.child_frame_id);
        let p = &self.pose;
        for x in [p.position.x, p.position.y, p.position.z] {
            w.f64(x);
        }
        for x in [
            p.orientation.x,
            p.orientation.y,
            p.orientation.z,
            p.orientation.w,
        ] {
            w.f64(x);
        }
        for &x in &self.pose_covariance {
            w.f64(x);
        }
        for v in [self.twist_linear, self.twist_angular] {
            for x in [v.x, v.y, v.z] {
                w.f64(x);
            }
        }
        for &x in &self.twist_covariance {
            w.f64(x);
        }
        w.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_tokens_have_rmw_zenohs_form() {
        let t = Ros2Topic::new(3, "sinsbench/imu", "sinsbench_imu").unwrap();
        assert_eq!(
            t.imu_key(),
            format!("3/sinsbench/imu/sensor_msgs::msg::dds_::Imu_/{IMU_TYPE_HASH}")
        );
        assert_eq!(
            t.node_token("abc"),
            "@ros2_lv/3/abc/0/0/NN/%/%/sinsbench_imu"
        );
        assert!(
            t.imu_publisher_token("abc")
                .starts_with("@ros2_lv/3/abc/0/10/MP/%/%/sinsbench_imu/%sinsbench%imu/")
        );
        for bad in ["", "a//b", "1a", "a b", "a/", "a*"] {
            assert!(Ros2Topic::new(0, bad, "n").is_err(), "{bad:?}");
        }
        assert!(Ros2Topic::new(0, "/imu", "a/b").is_err());
        assert_eq!(
            Ros2Topic::new(233, "/imu", "n"),
            Err(Ros2Error::Domain(233))
        );
    }

    #[test]
    fn the_domain_comes_from_the_flag_then_the_environment() {
        assert_eq!(resolve_domain_id(Some(4), Some("7")), Ok(4));
        assert_eq!(resolve_domain_id(None, Some(" 7 ")), Ok(7));
        assert_eq!(resolve_domain_id(None, Some("")), Ok(0));
        assert_eq!(resolve_domain_id(None, None), Ok(0));
        assert_eq!(
            resolve_domain_id(None, Some("x")),
            Err(Ros2Error::DomainEnv("x".into()))
        );
        assert_eq!(
            resolve_domain_id(None, Some("300")),
            Err(Ros2Error::Domain(300))
        );
    }

    #[test]
    fn the_attachment_round_trips_and_a_foreign_one_is_refused() {
        let gid = [7u8; GID_LEN];
        let a = attachment(42, 1_700_000_000_123, &gid);
        assert_eq!(a.len(), ATTACHMENT_LEN);
        assert_eq!(parse_attachment(&a), Ok((42, 1_700_000_000_123, gid)));
        assert_eq!(parse_attachment(&a[..20]), Err(Ros2Error::Attachment(20)));
    }

    #[test]
    fn an_imu_message_round_trips_through_cdr_with_its_encapsulation() {
        let m = Imu {
            header: Header {
                stamp: Time::from_ns(1_500_000_001),
                frame_id: "imu".into(),
            },
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            angular_velocity: Vector3 {
                x: 1e-3,
                y: -2.0,
                z: 3.5,
            },
            linear_acceleration: Vector3 {
                x: 0.0,
                y: 0.1,
                z: 9.81,
            },
            ..Default::default()
        };
        let b = m.to_cdr();
        // CDR little-endian: encapsulation 00 01 00 00; stamp (8 bytes), the string's
        // length with its NUL (4) and "imu\0" (4): the doubles start aligned at 16.
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(b.len(), 4 + 8 + 4 + 4 + 8 * (4 + 9 + 3 + 9 + 3 + 9));
        assert_eq!(Imu::from_cdr(&b).unwrap(), m);
        assert_eq!(
            m.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_001
            }
        );
    }

    fn odometry() -> Odometry {
        Odometry {
            header: Header {
                stamp: Time {
                    sec: 12,
                    nanosec: 500_000,
                },
                frame_id: "enu".into(),
            },
            child_frame_id: "imu".into(),
            pose: Pose {
                position: Vector3 {
                    x: 1.0,
                    y: -2.0,
                    z: 0.5,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.6,
                    w: 0.8,
                },
            },
            pose_covariance: std::array::from_fn(|i| i as f64),
            twist_linear: Vector3 {
                x: 1e-3,
                y: 2e-3,
                z: -3e-3,
            },
            ..Default::default()
        }
    }

    #[test]
    fn odometry_round_trips_and_its_layout_is_cdrs() {
        let m = odometry();
        let b = m.to_cdr();
        // header: stamp 8, "enu\0" with its length 8 (to 16); "imu\0" with its length
        // 8 (to 24); the doubles start aligned at 24: 7 + 36 + 6 + 36 of them.
        assert_eq!(b.len(), 4 + 24 + 8 * (7 + 36 + 6 + 36));
        assert_eq!(Odometry::from_cdr(&b).unwrap(), m);
        // A frame name of 5 bytes shifts the doubles to the next multiple of 8.
        let mut m5 = m.clone();
        m5.child_frame_id = "imu_1".into();
        let b5 = m5.to_cdr();
        assert_eq!(b5.len(), 4 + 32 + 8 * 85);
        assert_eq!(Odometry::from_cdr(&b5).unwrap(), m5);
    }

    #[test]
    fn hostile_odometry_is_refused_by_field_without_allocating() {
        let b = odometry().to_cdr();
        // A frame name announcing 4 GiB.
        let mut huge = b.clone();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = Odometry::from_cdr(&huge).unwrap_err().to_string();
        assert!(e.contains("header.frame_id") && e.contains("256"), "{e}");
        // Every truncation names a field.
        for n in 0..b.len() {
            assert!(Odometry::from_cdr(&b[..n]).is_err(), "{n}");
        }
        let mut long = b.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(
            Odometry::from_cdr(&long)
                .unwrap_err()
                .to_string()
                .contains("after")
        );
        let mut enc = b.clone();
        enc[1] = 7;
        assert!(
            Odometry::from_cdr(&enc)
                .unwrap_err()
                .to_string()
                .contains("encapsulation")
        );
        assert!(Odometry::from_cdr(&vec![0; MAX_ODOMETRY_BYTES + 1]).is_err());
        let mut nonul = b;
        nonul[19] = b'x';
        assert!(
            Odometry::from_cdr(&nonul)
                .unwrap_err()
                .to_string()
                .contains("NUL")
        );
    }

    #[test]
    fn odometry_keys_check_the_type_hash() {
        let t = Ros2Topic::new(0, "/ekf/odom", "n").unwrap();
        assert_eq!(
            t.odometry_subscription(),
            "0/ekf/odom/nav_msgs::msg::dds_::Odometry_/*"
        );
        let k = t.data_key(ODOMETRY_TYPE_NAME, ODOMETRY_TYPE_HASH);
        assert_eq!(check_odometry_key(&k), Ok(()));
        let e =
            check_odometry_key("0/ekf/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported")
                .unwrap_err()
                .to_string();
        assert!(
            e.contains("type hash") && e.contains("TypeHashNotSupported"),
            "{e}"
        );
    }
}
