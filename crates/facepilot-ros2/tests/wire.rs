//! The wire, byte for byte: CDR of our messages, rmw_zenoh's keys, tokens and attachment,
//! and the teleop planner's rules. No network.

use facepilot_protocol::Command;
use facepilot_ros2::keys::{Entity, KeyStyle, NodeName, Qos, attachment, dds_type, namespace, qualify};
use facepilot_ros2::msg::{
    CdrError, Header, Odometry, Quaternion, StringMsg, TfMessage, Time, Twist, TwistStamped, decode, encode,
};
use facepilot_ros2::teleop::{KEEPALIVE, Out};
use facepilot_ros2::{Motion, Planner};

#[test]
fn a_twist_is_52_bytes_of_little_endian_cdr_behind_its_header() {
    let b = encode(&Twist::planar(0.5, -1.25));
    assert_eq!(b.len(), 52);
    assert_eq!(&b[..4], &[0x00, 0x01, 0x00, 0x00]);
    assert_eq!(&b[4..12], &0.5f64.to_le_bytes());
    assert_eq!(&b[12..36], &[0u8; 24]); // linear y, z and angular x
    assert_eq!(&b[44..52], &(-1.25f64).to_le_bytes());
    assert_eq!(decode::<Twist>(&b).unwrap(), Twist::planar(0.5, -1.25));
}

#[test]
fn a_stamped_twist_pads_its_doubles_to_8_after_the_frame_name() {
    let m = TwistStamped {
        header: Header { stamp: Time { sec: 7, nanosec: 9 }, frame_id: "base_link".into() },
        twist: Twist::planar(1.0, 0.0),
    };
    let b = encode(&m);
    // stamp 8, length 4, "base_link\0" 10, 2 bytes of padding, 48 of doubles
    assert_eq!(b.len(), 4 + 8 + 4 + 10 + 2 + 48);
    assert_eq!(&b[12..16], &10u32.to_le_bytes());
    assert_eq!(&b[16..26], b"base_link\0");
    assert_eq!(&b[28..36], &1.0f64.to_le_bytes());
    assert_eq!(decode::<TwistStamped>(&b).unwrap(), m);
}

#[test]
fn odometry_and_tf_round_trip_and_big_endian_is_read_too() {
    let mut o = Odometry::default();
    o.header.frame_id = "r0/odom".into();
    o.child_frame_id = "r0/base_link".into();
    o.pose.pose.orientation = Quaternion::from_yaw(0.7);
    o.pose.covariance.0[35] = 0.01;
    o.twist.twist = Twist::planar(0.3, 0.1);
    let back: Odometry = decode(&encode(&o)).unwrap();
    assert_eq!(back, o);
    assert!((back.pose.pose.orientation.yaw() - 0.7).abs() < 1e-12);
    let tf = TfMessage { transforms: vec![Default::default(), Default::default()] };
    assert_eq!(decode::<TfMessage>(&encode(&tf)).unwrap(), tf);
    // A big-endian publisher's String.
    let mut be = vec![0x00, 0x00, 0x00, 0x00];
    be.extend_from_slice(&4u32.to_be_bytes());
    be.extend_from_slice(b"ARM\0");
    assert_eq!(decode::<StringMsg>(&be).unwrap().data, "ARM");
}

#[test]
fn bad_payloads_are_named_not_panics() {
    assert!(matches!(decode::<Twist>(&[0, 1]), Err(CdrError::Short(2))));
    assert!(matches!(decode::<Twist>(&[0, 7, 0, 0, 1, 2]), Err(CdrError::Encapsulation(7))));
    let cut = &encode(&Twist::planar(1.0, 1.0))[..30];
    let e = decode::<Twist>(cut).unwrap_err();
    assert!(e.to_string().contains("geometry_msgs/msg/Twist"), "{e}");
    // Another type on the topic: a TwistStamped is not a Twist, though it holds one's bytes.
    let stamped = encode(&TwistStamped::default());
    let e = decode::<Twist>(&stamped).unwrap_err();
    assert!(matches!(e, CdrError::Trailing { .. }), "{e}");
    // End padding to 4 bytes is a writer's right.
    let mut padded = encode(&StringMsg { data: "AB".into() });
    padded.push(0);
    assert_eq!(decode::<StringMsg>(&padded).unwrap().data, "AB");
    let mut huge = vec![0x00, 0x01, 0x00, 0x00];
    huge.extend_from_slice(&u32::MAX.to_le_bytes());
    assert!(decode::<StringMsg>(&huge).is_err());
}

const TWIST_HASH: &str = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a";

#[test]
fn keys_are_rmw_zenohs_or_the_bridges() {
    assert_eq!(dds_type("geometry_msgs/msg/Twist"), "geometry_msgs::msg::dds_::Twist_");
    let rmw = KeyStyle::Rmw { domain: 0 };
    assert_eq!(
        rmw.topic::<Twist>("/r0/cmd_vel"),
        format!("0/r0/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}")
    );
    assert_eq!(KeyStyle::Rmw { domain: 42 }.topic_any_type("/cmd_vel"), "42/cmd_vel/*/*");
    assert_eq!(KeyStyle::Bridge.topic::<Twist>("/r0/cmd_vel"), "r0/cmd_vel");
    assert_eq!(qualify("/", "cmd_vel"), "/cmd_vel");
    assert_eq!(qualify("/r0", "facepilot/command"), "/r0/facepilot/command");
    assert_eq!(qualify("/r0", "/tf"), "/tf");
    assert_eq!(namespace("r0").unwrap(), "/r0");
    assert_eq!(namespace("/fleet/r1/").unwrap(), "/fleet/r1");
    assert!(namespace("/0bad").is_err());
    assert!(namespace("/a//b").is_err());
    assert!(namespace("/a-b").is_err());
}

#[test]
fn liveliness_tokens_follow_rmw_zenoh() {
    let node =
        NodeName { domain: 0, zid: "a1b2".into(), id: 3, namespace: "/r0".into(), name: "facepilot_control".into() };
    assert_eq!(node.token(), "@ros2_lv/0/a1b2/3/3/NN/%/%r0/facepilot_control");
    let t = node.entity_token::<Twist>(Entity::Publisher, 5, "/r0/cmd_vel", Qos::reliable(10));
    assert_eq!(
        t,
        format!(
            "@ros2_lv/0/a1b2/3/5/MP/%/%r0/facepilot_control/%r0%cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}/::,10:,:,:,,"
        )
    );
    let root = NodeName { namespace: "/".into(), ..node };
    let s = root.entity_token::<Twist>(Entity::Subscriber, 6, "/cmd_vel", Qos { reliable: false, depth: 1 });
    assert!(s.starts_with("@ros2_lv/0/a1b2/3/6/MS/%/%/facepilot_control/%cmd_vel/"), "{s}");
    assert!(s.ends_with("/2::,1:,:,:,,"), "{s}");
}

#[test]
fn the_attachment_is_sequence_time_and_gid_in_33_bytes() {
    let gid: [u8; 16] = std::array::from_fn(|i| i as u8);
    let a = attachment(1, 1_700_000_000_123_456_789, &gid);
    assert_eq!(a.len(), 33);
    assert_eq!(&a[..8], &[1, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(&a[8..16], &[0x15, 0xcd, 0x85, 0x3d, 0xfe, 0x9c, 0x97, 0x17]);
    assert_eq!(a[16], 0x10);
    assert_eq!(&a[17..], &gid);
}

fn twist_of(outs: &[Out]) -> Option<Twist> {
    outs.iter().find_map(|o| match o {
        Out::Twist { twist, .. } => Some(*twist),
        _ => None,
    })
}

#[test]
fn the_planner_drives_turns_for_a_step_and_halts() {
    let mut p = Planner::new(Motion::default());
    let t0 = 1_000_000;
    let (_, outs) = p.command(Command::Forward, t0);
    assert_eq!(twist_of(&outs), Some(Twist::planar(0.3, 0.0)));
    // IS: the discrete command, and the faster twist at once.
    let (_, outs) = p.command(Command::IncreaseSpeed, t0 + 10);
    assert_eq!(outs[0], Out::Discrete("IS"));
    assert_eq!(twist_of(&outs), Some(Twist::planar(0.6, 0.0)));
    // Kept up every 100 ms while moving, not sooner.
    assert_eq!(p.tick(t0 + 50_000), None);
    let k = KEEPALIVE.as_micros() as u64;
    assert_eq!(p.tick(t0 + 10 + k), Some(Out::Twist { twist: Twist::planar(0.6, 0.0), halt: false }));
    // LT: 30° at 1 rad/s is 0.524 s of turning, then straight on.
    let (_, outs) = p.command(Command::TurnLeft, t0 + 200_000);
    assert_eq!(twist_of(&outs), Some(Twist::planar(0.6, 1.0)));
    assert_eq!(
        p.tick(t0 + 200_000 + 500_000).map(|o| matches!(o, Out::Twist { twist, .. } if twist.angular.z == 1.0)),
        Some(true)
    );
    assert_eq!(p.tick(t0 + 200_000 + 524_000), Some(Out::Twist { twist: Twist::planar(0.6, 0.0), halt: false }));
    // STOP: a halt, and nothing more from the clock.
    let (_, outs) = p.command(Command::Stop, t0 + 900_000);
    assert_eq!(outs, vec![Out::Twist { twist: Twist::default(), halt: true }]);
    assert_eq!(p.tick(t0 + 2_000_000), None);
    // A turn at rest ends in a halt.
    p.command(Command::TurnRight, t0 + 3_000_000);
    assert_eq!(p.tick(t0 + 3_600_000), Some(Out::Twist { twist: Twist::default(), halt: true }));
    // IS at rest publishes no twist.
    let (_, outs) = p.command(Command::IncreaseSpeed, t0 + 4_000_000);
    assert_eq!(outs, vec![Out::Discrete("IS")]);
}

#[test]
fn dis_latches_motion_until_arm_and_a_stall_halts() {
    let mut p = Planner::new(Motion::default());
    p.command(Command::Backward, 0);
    let (_, outs) = p.command(Command::Disarm, 10);
    assert_eq!(outs, vec![Out::Twist { twist: Twist::default(), halt: true }, Out::Discrete("DIS")]);
    for c in [Command::Forward, Command::Backward, Command::TurnLeft, Command::TurnRight] {
        let (why, outs) = p.command(c, 20);
        assert!(why.is_some() && outs.is_empty(), "{c} went out while DIS is latched");
    }
    // Non-motion commands still go out.
    assert_eq!(p.command(Command::RotateCamera, 30).1, vec![Out::Discrete("RC")]);
    assert_eq!(p.command(Command::Arm, 40).1, vec![Out::Discrete("ARM")]);
    assert_eq!(twist_of(&p.command(Command::Backward, 50).1), Some(Twist::planar(-0.3, 0.0)));
    assert_eq!(p.stalled(), Some(Out::Twist { twist: Twist::default(), halt: true }));
    assert_eq!(p.stalled(), None);
    assert_eq!(p.tick(10_000_000), None);
}
