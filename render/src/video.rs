//! Frames written as a video: GIF always (the pure-Rust `gif` encoder), MP4 when ffmpeg is on
//! PATH (raw RGB piped to it, H.264, yuv420p so every player plays it).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::Frame;
use crate::error::{Error, Result};

/// What a video file is, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoFormat {
    Gif,
    Mp4,
}

impl VideoFormat {
    pub fn of(path: &Path) -> Result<VideoFormat> {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("gif") => Ok(VideoFormat::Gif),
            Some(e) if e.eq_ignore_ascii_case("mp4") => Ok(VideoFormat::Mp4),
            _ => Err(Error::Video {
                path: path.into(),
                message: "the file must end in .gif or .mp4".into(),
            }),
        }
    }
}

/// Writes `frames` (all of one size) at `fps` frames per second; the format follows the
/// extension. The file appears whole or not at all (written beside it, then renamed).
pub fn write_video(path: &Path, frames: &[Frame], fps: f64) -> Result<()> {
    let format = VideoFormat::of(path)?;
    let first = frames.first().ok_or_else(|| Error::Video {
        path: path.into(),
        message: "no frames to write".into(),
    })?;
    let partial = PathBuf::from(format!("{}.partial", path.display()));
    let written = match format {
        VideoFormat::Gif => write_gif(&partial, frames, fps, first),
        VideoFormat::Mp4 => write_mp4(&partial, frames, fps, first),
    };
    if let Err(e) = written {
        let _ = std::fs::remove_file(&partial);
        return Err(e);
    }
    std::fs::rename(&partial, path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })
}

fn write_gif(path: &Path, frames: &[Frame], fps: f64, first: &Frame) -> Result<()> {
    let bad = |message: String| Error::Video {
        path: path.into(),
        message,
    };
    let file = std::fs::File::create(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let mut encoder = gif::Encoder::new(
        std::io::BufWriter::new(file),
        first.width as u16,
        first.height as u16,
        &[],
    )
    .map_err(|e| bad(e.to_string()))?;
    encoder
        .set_repeat(gif::Repeat::Infinite)
        .map_err(|e| bad(e.to_string()))?;
    // GIF counts delays in hundredths of a second; browsers treat less than 2 as 10.
    let delay = (100.0 / fps).round().max(2.0) as u16;
    for frame in frames {
        let mut gif_frame =
            gif::Frame::from_rgb_speed(frame.width as u16, frame.height as u16, &frame.rgb, 10);
        gif_frame.delay = delay;
        encoder
            .write_frame(&gif_frame)
            .map_err(|e| bad(e.to_string()))?;
    }
    encoder
        .into_inner()
        .map_err(|e| bad(e.to_string()))?
        .flush()
        .map_err(|source| Error::Io {
            path: path.into(),
            source,
        })
}

fn write_mp4(path: &Path, frames: &[Frame], fps: f64, first: &Frame) -> Result<()> {
    let bad = |message: String| Error::Video {
        path: path.into(),
        message,
    };
    let mut child = Command::new("ffmpeg")
        .args([
            "-loglevel",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
        ])
        .args(["-s", &format!("{}x{}", first.width, first.height)])
        .args(["-r", &format!("{fps}"), "-i", "-"])
        // yuv420p needs even sides.
        .args([
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-pix_fmt",
            "yuv420p",
        ])
        .args(["-f", "mp4"])
        .arg(path)
        .stdin(Stdio::piped())
        .spawn()
        .map_err(|e| {
            bad(format!(
                "MP4 needs ffmpeg on PATH ({e}); install it, or write a .gif"
            ))
        })?;
    let mut stdin = child.stdin.take().expect("piped stdin");
    for frame in frames {
        if let Err(e) = stdin.write_all(&frame.rgb) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(bad(format!("ffmpeg stopped reading frames: {e}")));
        }
    }
    drop(stdin);
    let status = child.wait().map_err(|e| bad(e.to_string()))?;
    if !status.success() {
        return Err(bad(format!("ffmpeg failed ({status})")));
    }
    Ok(())
}
