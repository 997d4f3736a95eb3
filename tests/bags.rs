//! ROS 2 bags (MCAP): the fixtures of tests/fixtures/bags/gen_bags.py, written by the reference
//! Python writers (`mcap`, `mcap-ros2-support`), read as sequences; every image encoding gives
//! the pixels of the same frame read from a file; the camera comes from CameraInfo; a run on a
//! bag gives the motions of the same frames from a folder, bit for bit, and its
//! `--odometry-out` bag reads back (here with the `mcap` crate; tests/fixtures/bags/
//! check_odometry.py reads it with the Python reader) to the poses of trajectory.tum.
//!
//! Everything here but the `gpu_` test runs without a GPU.

mod common;
use common::{posefm, read, s};

use std::path::{Path, PathBuf};
use std::process::Command;

use posefm::geometry::{Distortion, Intrinsics};
use posefm::io::bag::cdr::{CdrReader, CdrWriter};
use posefm::io::bag::{self, BagImages};
use posefm::io::trajectory;
use posefm::run;

fn fixture(name: &str) -> PathBuf {
    common::repo("tests/fixtures/bags").join(name)
}

const STAMPS: [f64; 3] = [1_700_000_000.0, 1_700_000_000.1, 1_700_000_000.2];

#[test]
fn every_encoding_decodes_as_the_same_frame_from_a_file() {
    let bag = fixture("cameras.mcap");
    let k = Intrinsics::new(200.0, 210.0, 16.0, 12.0).unwrap();
    let topics = [
        ("/rgb8/image_raw", "rgb/frame{i}.png"),
        ("/bgr8/image_raw", "rgb/frame{i}.png"),
        ("/png/image_raw/compressed", "rgb/frame{i}.png"),
        ("/rgba8/image_raw", "rgba/frame{i}.png"),
        ("/bgra8/image_raw", "rgba/frame{i}.png"),
        ("/mono8/image_raw", "mono8/frame{i}.png"),
        ("/mono16/image_raw", "mono16/frame{i}.png"),
        ("/mono16be/image_raw", "mono16/frame{i}.png"),
        ("/jpeg/image_raw/compressed", "jpeg/frame{i}.jpg"),
    ];
    for (topic, file) in topics {
        let seq = bag::sequence(&bag, Some(topic), Some(k), None).unwrap();
        assert_eq!(seq.timestamps(), STAMPS, "{topic}");
        assert_eq!(run::check_images(&seq.frames).unwrap(), (32, 24), "{topic}");
        let first = seq.frames[0].message.as_ref().unwrap();
        let mut images = BagImages::open(&bag, first).unwrap();
        for (i, frame) in seq.frames.iter().enumerate() {
            let m = frame.message.as_ref().unwrap();
            assert_eq!((m.topic.as_str(), m.index), (topic, i));
            let from_bag = images.load(m.index).unwrap();
            let path = fixture("images").join(file.replace("{i}", &i.to_string()));
            let from_file = posefm::io::image::load_frame(&path).unwrap();
            assert!(
                from_bag.rgba == from_file.rgba,
                "{topic} message {i} differs from {}",
                path.display()
            );
        }
    }
}

#[test]
fn the_camera_comes_from_camera_info() {
    let seq = bag::sequence(&fixture("single.mcap"), None, None, None).unwrap();
    let plumb_bob = Distortion::RadialTangential([0.01, -0.002, 0.0005, 0.0003, 0.0]);
    let k = Intrinsics::new(200.0, 210.0, 16.0, 12.0).unwrap();
    assert_eq!(seq.intrinsics, k.with_distortion(plumb_bob).unwrap());
    assert_eq!(seq.name, "single");
    assert_eq!(seq.frames.len(), 3);
    assert!(seq.notes[0].ends_with(
        "single.mcap: camera from /cam/camera_info: fx=200 fy=210 cx=16 cy=12, plumb_bob [0.01, -0.002, 0.0005, 0.0003, 0.0]"
    ), "{:?}", seq.notes);
    // CameraInfo's size, which the run scales to the frames as a --calib file's.
    let stated = seq.calibrated_size.as_ref().unwrap();
    assert_eq!((stated.width, stated.height), (32, 24));
    assert!(
        stated.source.ends_with("single.mcap: /cam/camera_info"),
        "{}",
        stated.source
    );
    let cameras = fixture("cameras.mcap");
    let rgb = bag::sequence(&cameras, Some("/rgb8/image_raw"), None, None).unwrap();
    assert_eq!(
        rgb.intrinsics.distortion,
        Distortion::RationalPolynomial([
            0.01, -0.002, 0.0005, 0.0003, 0.0001, 0.002, -0.001, 0.0005
        ])
    );
    let jpeg = bag::sequence(&cameras, Some("/jpeg/image_raw/compressed"), None, None).unwrap();
    assert_eq!(
        jpeg.intrinsics.distortion,
        Distortion::Equidistant([0.1, 0.01, -0.002, 0.0005])
    );
    // --calib / --intrinsics take the place of CameraInfo; --frames selects messages.
    let seq = bag::sequence(&fixture("single.mcap"), None, Some(k), Some((1, None))).unwrap();
    assert_eq!((seq.intrinsics, seq.first, seq.total), (k, 1, 3));
    assert_eq!(seq.calibrated_size, None);
    assert_eq!(seq.frames[0].message.as_ref().unwrap().index, 1);
}

#[test]
fn bag_info_lists_topics_types_counts_and_rates() {
    let o = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["bag-info", s(&fixture("single.mcap"))])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        format!(
            "topic             type                        messages  rate [Hz]\n\
             /cam/camera_info  sensor_msgs/msg/CameraInfo         1          -\n\
             /cam/image_raw    sensor_msgs/msg/Image              3     10.000  (images)\n\
             # {}: 2 topics, 4 messages over 0.200 s\n",
            s(&fixture("single.mcap"))
        )
    );
}

/// `--skip-bad-frames` before the GPU starts: a message that cannot be read is set aside with
/// its reason, as an unreadable image file is.
#[test]
fn skip_bad_frames_sets_bad_messages_aside() {
    let bad = fixture("bad.mcap");
    let k = Intrinsics::new(200.0, 210.0, 16.0, 12.0).unwrap();
    let seq = bag::sequence(&bad, Some("/yuv/image_raw"), Some(k), None).unwrap();
    let (size, skipped) = run::check_images_skipping(&seq.frames).unwrap();
    assert_eq!(size, (32, 24));
    let got: Vec<(usize, &Path, &str)> = skipped
        .iter()
        .map(|s| (s.frame, s.path.as_path(), s.reason.as_str()))
        .collect();
    let why = "frame 1: /yuv/image_raw message 1: encoding 'yuv422' is not supported (rgb8, bgr8, rgba8, bgra8, mono8 or mono16)";
    assert_eq!(got, [(1, bad.as_path(), why)]);
}

/// Reads a bag as a run does: the sequence, then every readable frame's pixels.
fn read_bag(path: &Path) -> Result<usize, String> {
    let k = Intrinsics::new(200.0, 210.0, 16.0, 12.0).unwrap();
    let seq = bag::sequence(path, None, Some(k), None).map_err(|e| e.to_string())?;
    let Some(first) = seq.frames[0].message.as_ref() else {
        return Err("a bag frame without its message".into());
    };
    let mut images = BagImages::open(path, first).map_err(|e| e.to_string())?;
    let mut decoded = 0;
    for f in &seq.frames {
        let m = f.message.as_ref().unwrap();
        if m.header.is_ok() {
            decoded += images.load(m.index).is_ok() as usize;
        }
    }
    Ok(decoded)
}

/// Truncated and corrupted bags give frames or errors, never a panic (the MCAP reader, the CDR
/// decoder, the image checks and `bag-info` together).
#[test]
fn corrupt_bags_give_errors_not_panics() {
    let tmp = common::TempDir::new("bags", "corrupt");
    let good = std::fs::read(fixture("single.mcap")).unwrap();
    let path = tmp.0.join("b.mcap");
    let mut outcomes = [0usize; 2];
    // Every byte of the first KiB (magic, header, schemas, channels), then every 16th.
    let positions: Vec<usize> = (0..good.len())
        .filter(|&p| p < 1024 || p % 16 == 0)
        .collect();
    for (p, cut) in positions.iter().flat_map(|&p| [(p, true), (p, false)]) {
        let mut bytes = good.clone();
        match cut {
            true => bytes.truncate(p),
            false => bytes[p] ^= 0x5a,
        }
        std::fs::write(&path, &bytes).unwrap();
        let read = || {
            let _ = bag::info_text(&path);
            read_bag(&path)
        };
        match std::panic::catch_unwind(read) {
            Ok(r) => outcomes[r.is_ok() as usize] += 1,
            Err(_) => panic!(
                "{} at byte {p}: a panic",
                ["corrupted", "cut"][cut as usize]
            ),
        }
    }
    println!(
        "{} corrupt bags: {} listed (frames that cannot be read marked as such), {} refused",
        2 * positions.len(),
        outcomes[1],
        outcomes[0]
    );
    assert!(outcomes[0] > 0 && outcomes[1] > 0);
}

/// A motions.csv row without its stamps (t0, t1), which a bag has and a folder has not.
fn without_stamps(csv: &str) -> Vec<String> {
    csv.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [&f[..1], &f[3..]].concat().join(",")
        })
        .collect()
}

/// One nav_msgs/Odometry: (stamp, frame_id, child_frame_id, pose x y z qx qy qz qw, pose
/// covariance, twist, twist covariance).
type Odometry = (
    (i32, u32),
    String,
    String,
    [f64; 7],
    [f64; 36],
    [f64; 6],
    [f64; 36],
);

fn parse_odometry(data: &[u8]) -> Odometry {
    let mut r = CdrReader::new(data).unwrap();
    let stamp = (r.i32("sec").unwrap(), r.u32("nanosec").unwrap());
    let frame = r.string("frame_id").unwrap();
    let child = r.string("child_frame_id").unwrap();
    let pose = r.f64_array("pose").unwrap();
    let pose_cov = r.f64_array("pose covariance").unwrap();
    let twist = r.f64_array("twist").unwrap();
    let twist_cov = r.f64_array("twist covariance").unwrap();
    assert!(
        r.u8("past the end").is_err(),
        "nothing after the twist covariance"
    );
    (stamp, frame, child, pose, pose_cov, twist, twist_cov)
}

#[test]
fn gpu_bag_run_gives_the_motions_of_the_same_frames_from_a_folder() {
    let out = common::repo("target/tmp/bags-run");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let weights = out.join("w.safetensors");
    posefm::synth::synth_weights(posefm::ModelKind::PoseFm, 7)
        .save(&weights)
        .unwrap();
    let common_args = ["--samples", "2", "--steps", "2", "--seed", "3"];
    let (bag_out, folder_out) = (out.join("bag"), out.join("folder"));
    let odometry = out.join("odometry.mcap");
    let single = fixture("single.mcap");
    let o = posefm(
        &[
            &["run", "--weights", s(&weights), "--out", s(&bag_out)][..],
            &["--bag", s(&single), "--odometry-out", s(&odometry)],
            &common_args,
        ]
        .concat(),
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("note: "), "the camera is noted: {stderr}");
    // The same frames from a folder, with the camera of the bag's CameraInfo given by hand.
    let images = fixture("images/rgb");
    let k = "--intrinsics=200,210,16,12,0.01,-0.002,0.0005,0.0003,0";
    let o = posefm(
        &[
            &["run", "--weights", s(&weights), "--out", s(&folder_out)][..],
            &["--images", s(&images), k],
            &common_args,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let (bag_samples, folder_samples) = (
        read(&bag_out.join("samples.csv")),
        read(&folder_out.join("samples.csv")),
    );
    assert_eq!(bag_samples, folder_samples, "the samples, bit for bit");
    assert_eq!(
        without_stamps(&read(&bag_out.join("motions.csv"))),
        without_stamps(&read(&folder_out.join("motions.csv")))
    );
    let tum = trajectory::read(&bag_out.join("trajectory.tum"), None).unwrap();
    assert_eq!(tum.stamps.as_deref().unwrap(), STAMPS);
    let single_path = s(&single);
    assert_eq!(
        read(&bag_out.join("frames.csv")),
        format!(
            "frame,timestamp,file,topic,message\n\
             0,1700000000,{single_path},/cam/image_raw,0\n\
             1,1700000000.1,{single_path},/cam/image_raw,1\n\
             2,1700000000.2,{single_path},/cam/image_raw,2\n"
        )
    );
    let images_path = s(&images);
    assert_eq!(
        read(&folder_out.join("frames.csv")),
        format!(
            "frame,timestamp,file,topic,message\n\
             0,0,{images_path}/frame0.png,,\n\
             1,1,{images_path}/frame1.png,,\n\
             2,2,{images_path}/frame2.png,,\n"
        )
    );

    // The odometry bag, read back with the mcap crate: 3 Odometry and 3 PoseStamped messages,
    // then one Path; the poses those of trajectory.tum, the header stamps the bag's.
    let bytes = std::fs::read(&odometry).unwrap();
    let mut odometry_msgs = Vec::new();
    let mut topics = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(
            (
                schema.encoding.as_str(),
                m.channel.message_encoding.as_str()
            ),
            ("ros2msg", "cdr")
        );
        topics.push((m.channel.topic.clone(), schema.name.clone()));
        if m.channel.topic == "/posefm/odometry" {
            odometry_msgs.push(parse_odometry(&m.data));
        }
    }
    let odom = (
        "/posefm/odometry".to_string(),
        "nav_msgs/msg/Odometry".to_string(),
    );
    let pose = (
        "/posefm/pose".to_string(),
        "geometry_msgs/msg/PoseStamped".to_string(),
    );
    let path = ("/posefm/path".to_string(), "nav_msgs/msg/Path".to_string());
    assert_eq!(
        topics,
        [
            odom.clone(),
            pose.clone(),
            odom.clone(),
            pose.clone(),
            odom,
            pose,
            path
        ]
    );
    let stamps = [
        (1_700_000_000, 0),
        (1_700_000_000, 100_000_000),
        (1_700_000_000, 200_000_000),
    ];
    let covs = read(&bag_out.join("covariances.csv"));
    for (i, (msg, p)) in odometry_msgs.iter().zip(&tum.poses).enumerate() {
        let q = p.quaternion();
        assert_eq!(msg.0, stamps[i]);
        assert_eq!((msg.1.as_str(), msg.2.as_str()), ("odom", "camera"));
        let want = [p.t.x, p.t.y, p.t.z, q.x, q.y, q.z, q.w];
        let diff = msg
            .3
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            diff <= 1e-9,
            "pose {i}: {:?} against trajectory.tum's {want:?}",
            msg.3
        );
        if i > 0 {
            // The twist covariance is covariances.csv's over dt^2 (dt = 0.1 s).
            let row: Vec<f64> = covs
                .lines()
                .nth(i)
                .unwrap()
                .split(',')
                .skip(3)
                .map(|v| v.parse().unwrap())
                .collect();
            let dt = STAMPS[i] - STAMPS[i - 1];
            for (got, want) in msg.6.iter().zip(&row) {
                assert!(
                    (got - want / (dt * dt)).abs() <= 1e-12 * want.abs().max(1e-300),
                    "{got} {want}"
                );
            }
        } else {
            assert_eq!(msg.5, [0.0; 6]);
            assert_eq!(msg.6[0], -1.0);
        }
    }
    println!(
        "left for tests/fixtures/bags/check_odometry.py: {} and {}",
        odometry.display(),
        bag_out.display()
    );
}

/// `--skip-bad-frames` on a bag as on a folder: a message whose header reads but whose pixels
/// do not (a JPEG cut short) is left out when the stream reaches it, listed in skipped.csv,
/// and the pair after it spans the gap.
#[test]
fn gpu_bag_run_skips_a_message_that_does_not_decode() {
    let tmp = common::TempDir::new("bags", "skip");
    let weights = tmp.0.join("w.safetensors");
    posefm::synth::synth_weights(posefm::ModelKind::PoseFm, 7)
        .save(&weights)
        .unwrap();
    let (bad, out) = (fixture("bad.mcap"), tmp.0.join("out"));
    let topic = "/cutjpeg/image_raw/compressed";
    let o = posefm(&[
        "run",
        "--weights",
        s(&weights),
        "--out",
        s(&out),
        "--bag",
        s(&bad),
        "--topic",
        topic,
        "--intrinsics=200,210,16,12",
        "--samples",
        "2",
        "--steps",
        "2",
        "--skip-bad-frames",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let why = format!("frame 1: {topic} message 1: truncated JPEG: no end-of-image marker");
    assert_eq!(
        read(&out.join("skipped.csv")),
        format!("frame,path,reason\n1,{},{why}\n", s(&bad))
    );
    assert!(
        stderr.contains(&format!("note: skipped {}: {why}", s(&bad))),
        "{stderr}"
    );
    let frames: Vec<String> = read(&out.join("frames.csv"))
        .lines()
        .skip(1)
        .map(String::from)
        .collect();
    assert_eq!(
        frames,
        [
            format!("0,1700000000,{},{topic},0", s(&bad)),
            format!("2,1700000000.2,{},{topic},2", s(&bad)),
        ]
    );
    let motions = read(&out.join("motions.csv"));
    assert!(
        motions.lines().nth(1).unwrap().ends_with(",0,2"),
        "{motions}"
    );
}

/// A sensor_msgs/Image in CDR: mono8, `w x h`, every pixel `value`.
fn mono8_message(stamp: (i32, u32), w: u32, h: u32, value: u8) -> Vec<u8> {
    let mut c = CdrWriter::new();
    c.i32(stamp.0);
    c.u32(stamp.1);
    c.string("cam");
    c.u32(h);
    c.u32(w);
    c.string("mono8");
    c.u8(0);
    c.u32(w);
    c.bytes(&vec![value; (w * h) as usize]);
    c.finish()
}

/// Two MCAP channels with the same image topic (as a merge of two bags can write): the frames
/// are one channel's messages, listed and decoded alike, never the other channel's.
#[test]
fn one_topic_on_two_channels_reads_one_channel() {
    let tmp = common::TempDir::new("bags", "channels");
    let path = tmp.0.join("two.mcap");
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let schema = w
        .add_schema("sensor_msgs/msg/Image", "ros2msg", b"")
        .unwrap();
    // Channels that differ only in their metadata (the writer merges identical ones).
    let mut channel = |source: &str| {
        let metadata = [("source".to_string(), source.to_string())].into();
        w.add_channel(schema, "/cam/image_raw", "cdr", &metadata)
            .unwrap()
    };
    let (first, second) = (channel("a"), channel("b"));
    // Interleaved: channel `first` has values 10, 11, 12 at stamps 1, 2, 3 s; `second` 200+.
    for i in 0..3u32 {
        for (channel, value) in [(first, 10 + i), (second, 200 + i)] {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i,
                log_time: (i as u64 + 1) * 1_000_000_000,
                publish_time: 0,
            };
            let stamp = (i as i32 + 1, value);
            w.write_to_known_channel(&header, &mono8_message(stamp, 4, 2, value as u8))
                .unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    let k = Intrinsics::new(4.0, 4.0, 2.0, 1.0).unwrap();
    let seq = bag::sequence(&path, None, Some(k), None).unwrap();
    let stamps: Vec<(i32, u32)> = seq
        .frames
        .iter()
        .map(|f| f.message.as_ref().unwrap().stamp)
        .collect();
    assert_eq!(stamps, [(1, 10), (2, 11), (3, 12)]);
    assert!(
        seq.notes[0].ends_with(&format!("/cam/image_raw is on 2 channels: the frames are channel {first}'s messages, not those of channel {second}")),
        "{:?}",
        seq.notes
    );
    let mut images = BagImages::open(&path, seq.frames[0].message.as_ref().unwrap()).unwrap();
    for (i, f) in seq.frames.iter().enumerate() {
        let img = images.load(f.message.as_ref().unwrap().index).unwrap();
        assert_eq!(img.rgba[0], 10 + i as u8, "frame {i}");
    }
}

/// Three 4x2 mono8 images (every pixel 0x77) in uncompressed chunks of `chunk_size` bytes,
/// with one pixel of the second image changed after writing.
fn bag_with_a_damaged_pixel(path: &Path, chunk_size: u64) {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(None)
        .chunk_size(Some(chunk_size))
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    let schema = w
        .add_schema("sensor_msgs/msg/Image", "ros2msg", b"")
        .unwrap();
    let channel = w
        .add_channel(schema, "/cam/image_raw", "cdr", &Default::default())
        .unwrap();
    for i in 0..3u32 {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i,
            log_time: (i as u64 + 1) * 1_000_000_000,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, &mono8_message((i as i32 + 1, 0), 4, 2, 0x77))
            .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let mut bytes = std::fs::read(path).unwrap();
    let second_image = (bytes.windows(8).enumerate())
        .filter(|(_, w)| *w == [0x77; 8])
        .nth(1)
        .unwrap()
        .0;
    bytes[second_image] = 0x78;
    std::fs::write(path, &bytes).unwrap();
}

/// A damaged pixel in an uncompressed chunk is found by the chunk's CRC before its messages are
/// listed, so the frame is one that cannot be read, not an image with a wrong pixel; when the
/// chunk also held the channels, the error says the bag is corrupt rather than only empty.
#[test]
fn a_damaged_chunk_is_refused_before_its_images_are_used() {
    let tmp = common::TempDir::new("bags", "crc");
    let k = Intrinsics::new(4.0, 4.0, 2.0, 1.0).unwrap();
    // A chunk per message: the first holds the schema and channel too.
    let path = tmp.0.join("chunks.mcap");
    bag_with_a_damaged_pixel(&path, 1);
    let seq = bag::sequence(&path, None, Some(k), None).unwrap();
    let headers: Vec<_> = (seq.frames.iter())
        .map(|f| f.message.as_ref().unwrap().header.clone())
        .collect();
    assert_eq!(headers[0], Ok((4, 2)));
    let e = headers[1].as_ref().unwrap_err();
    assert!(
        e.starts_with("/cam/image_raw message 1: the bag cannot be read from here on")
            && e.contains("Chunk CRC failed"),
        "{e}"
    );
    // One chunk for everything: no channel can be read.
    let path = tmp.0.join("one.mcap");
    bag_with_a_damaged_pixel(&path, 1 << 20);
    let e = bag::sequence(&path, None, Some(k), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("topics: none") && e.contains("Chunk CRC failed"),
        "{e}"
    );
}

/// A bag whose summary (after the messages) is damaged still runs, with a note, and
/// `bag-info` lists it the same way instead of refusing it.
#[test]
fn a_damaged_summary_still_lists_every_message() {
    let tmp = common::TempDir::new("bags", "summary");
    let good = std::fs::read(fixture("single.mcap")).unwrap();
    let path = tmp.0.join("s.mcap");
    let k = Intrinsics::new(4.0, 4.0, 2.0, 1.0).unwrap();
    let mut damaged = 0;
    // The last 300 bytes hold the summary and the footer.
    for p in good.len().saturating_sub(300)..good.len() {
        let mut bytes = good.clone();
        bytes[p] ^= 0x5a;
        std::fs::write(&path, &bytes).unwrap();
        let Ok(seq) = bag::sequence(&path, None, Some(k), None) else {
            continue;
        };
        if !seq
            .notes
            .iter()
            .any(|n| n.contains("the summary after the messages"))
        {
            continue;
        }
        damaged += 1;
        let info = bag::info_text(&path).unwrap_or_else(|e| panic!("byte {p}: {e}"));
        assert!(
            info.contains("# note: the summary after the messages is truncated or corrupt"),
            "byte {p}: {info}"
        );
    }
    assert!(damaged > 0, "no damaged summary among the last 300 bytes");
}
