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

use serde::{Deserialize, Serialize};

/// The DDS type name of `sensor_msgs/msg/Imu`.
pub const IMU_TYPE_NAME: &str = "sensor_msgs::msg::dds_::Imu_";
/// The type hash (REP-2016, `RIHS01`) of `sensor_msgs/msg/Imu` as ROS 2 Jazzy defines
/// it (the tests compute it independently with the `rosbags` type store).
pub const IMU_TYPE_HASH: &str =
    "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b";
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
    #[error(
        "attachment of {0} bytes: must be {ATTACHMENT_LEN} (sequence, time, GID length 16, GID)"
    )]
    Attachment(usize),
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

    /// The data key of the IMU topic.
    pub fn imu_key(&self) -> String {
        format!(
            "{}/{}/{IMU_TYPE_NAME}/{IMU_TYPE_HASH}",
            self.domain_id,
            &self.topic[1..]
        )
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

    /// A message from CDR (either endianness).
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, String> {
        cdr::deserialize(bytes).map_err(|e| e.to_string())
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
}
