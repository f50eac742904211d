//! `pofd render`: videos of a policy and of a demonstration, read back by a standard decoder
//! (Pillow, from PyPI; scripts/setup.sh installs it).

use std::path::Path;

use pofd_e2e::{pofd, pofd_ok, scratch, up_cartpole_sparse};

/// (frames, width, height) of a GIF as Pillow reads it.
fn pillow_reads(gif: &Path) -> (usize, u32, u32) {
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import sys; from PIL import Image; im = Image.open(sys.argv[1]); \
             print(im.format, im.n_frames, im.size[0], im.size[1])",
        ])
        .arg(gif)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "Pillow cannot read {} (scripts/setup.sh installs it): {}",
        gif.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let fields: Vec<&str> = text.split_whitespace().collect();
    assert_eq!(fields[0], "GIF", "{text}");
    (
        fields[1].parse().unwrap(),
        fields[2].parse().unwrap(),
        fields[3].parse().unwrap(),
    )
}

/// The frame count `pofd render` reports on stderr.
fn reported_frames(stderr: &[u8]) -> usize {
    let text = String::from_utf8_lossy(stderr);
    let after = text
        .split(": ")
        .nth(1)
        .expect("a `wrote FILE: N frames` line");
    after.split(' ').next().unwrap().parse().unwrap()
}

/// `pofd render` of `source` into a `width` x `height` GIF, read back by Pillow: its size, and
/// the frame count the command reported; returns that count.
fn render_gif(source: &[&str], (width, height): (u32, u32), gif: &Path) -> usize {
    let (w, h) = (width.to_string(), height.to_string());
    let mut args = vec!["render"];
    args.extend(source);
    args.extend([
        "--width",
        &w,
        "--height",
        &h,
        "--out",
        gif.to_str().unwrap(),
    ]);
    let out = pofd_ok(&args);
    let (frames, read_w, read_h) = pillow_reads(gif);
    assert_eq!((read_w, read_h), (width, height));
    assert_eq!(frames, reported_frames(&out.stderr));
    frames
}

#[test]
fn a_policy_and_a_demonstration_render_to_gifs_that_pillow_reads() {
    let dir = scratch("render");
    let run = dir.join("cartpole");
    pofd_ok(&[
        "train",
        "--env",
        "CartPole-v1",
        "--steps",
        "2048",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    let checkpoint = run.join("final.ckpt");
    let source = [
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--episodes",
        "2",
    ];
    let frames = render_gif(&source, (120, 80), &dir.join("policy.gif"));
    assert!(frames > 2, "two episodes make more than two frames");

    let source = ["--demo", "builtin:hopper-v4", "--env", "Hopper-v4"];
    let frames = render_gif(&source, (64, 48), &dir.join("demo.gif"));
    // The builtin demonstration is one episode of 272 steps at 125 a second, drawn every
    // third step (91 frames), and its last step.
    assert_eq!(frames, 92);
}

#[test]
fn a_video_of_an_unknown_kind_or_a_missing_source_is_refused_by_name() {
    let dir = scratch("render-bad");
    let avi = dir.join("x.avi");
    let out = pofd()
        .args([
            "render",
            "--demo",
            "builtin:hopper-v4",
            "--env",
            "Hopper-v4",
            "--out",
        ])
        .arg(&avi)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(".gif or .mp4"), "{err}");
    assert!(!avi.exists());
    let out = pofd()
        .args([
            "render",
            "--demo",
            "builtin:hopper-v4",
            "--env",
            "Walker2d-v4",
            "--out",
        ])
        .arg(dir.join("w.gif"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("Hopper-v4") || err.contains("obs"), "{err}");
    assert!(!dir.join("w.gif").exists());
}

/// The clips `--video-every` left in `run` (the run's stderr says how many), each a GIF
/// Pillow reads at half gymnasium's CartPole size.
fn assert_clips(run: &Path, stderr: &[u8]) {
    let stderr = String::from_utf8_lossy(stderr);
    let line = stderr
        .lines()
        .find(|l| l.starts_with("videos: "))
        .unwrap_or_else(|| panic!("no videos line: {stderr}"));
    let written: usize = line["videos: ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let mut clips: Vec<_> = std::fs::read_dir(run.join("videos"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    clips.sort();
    assert!(written >= 1 && clips.len() == written, "{line}: {clips:?}");
    for clip in &clips {
        let name = clip.file_name().unwrap().to_str().unwrap();
        assert!(
            name.starts_with("iter-") && name.ends_with(".gif"),
            "{name}"
        );
        let (frames, w, h) = pillow_reads(clip);
        assert_eq!((w, h), (300, 200), "half gymnasium's 600 x 400");
        assert!(frames >= 2, "{name}: {frames} frames");
    }
}

#[test]
fn training_with_video_every_writes_clips_into_the_run_directory() {
    let dir = scratch("video-every");
    let run = dir.join("run");
    let out = pofd_ok(&[
        "train",
        "--env",
        "CartPole-v1",
        "--preset",
        "none",
        "--steps",
        "8192",
        "--video-every",
        "1",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_clips(&run, &out.stderr);
}

#[test]
fn up_with_video_every_has_its_learner_write_clips() {
    let dir = scratch("up-video-every");
    let run = dir.join("run");
    let out = up_cartpole_sparse("up-video-every", 1)
        .args(["--steps", "16384", "--video-every", "2", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_clips(&run, &out.stderr);
    // Refused before anything starts, not by a learner restarted over and over.
    let out = up_cartpole_sparse("up-video-zero", 1)
        .args(["--steps", "16384", "--video-every", "0", "--out"])
        .arg(dir.join("zero"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--video-every must be at least 1"),
        "{err}"
    );
    assert!(!dir.join("zero").join("store").exists(), "{err}");
}

/// With ffmpeg on PATH, an .mp4 that ffprobe reads (H.264, sides padded to even); without
/// it, a refusal that says what to install, and no file.
#[test]
fn an_mp4_goes_through_ffmpeg_or_is_refused_naming_it() {
    let dir = scratch("render-mp4");
    let mp4 = dir.join("cartpole.mp4");
    let out = pofd()
        .args([
            "render",
            "--demo",
            "builtin:cartpole-v1",
            "--env",
            "CartPole-v1",
        ])
        .args(["--width", "121", "--height", "81", "--out"])
        .arg(&mp4)
        .output()
        .unwrap();
    let has_ffmpeg = std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_ffmpeg {
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("MP4 needs ffmpeg"), "{err}");
        assert!(!mp4.exists());
        return;
    }
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let probe = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-show_entries"])
        .args([
            "stream=codec_name,width,height,nb_read_frames",
            "-of",
            "csv=p=0",
        ])
        .arg(&mp4)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&probe.stdout);
    // The builtin demonstration: 48 steps, every one drawn at CartPole's 50 a second.
    assert_eq!(text.trim(), "h264,122,82,48", "{text}");
}
