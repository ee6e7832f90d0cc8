//! MP4 camera streams through FFmpeg's own libraries (ffmpeg-next on Debian's libav*): frames decoded
//! in order with their presentation times (AV1 through dav1d, H.264, ...) and RGB frames encoded to
//! H.264 (x264) or AV1 (SVT-AV1) at a fixed rate, as LeRobot records them.

use ff::format::Pixel;
use ff::software::scaling::{Context as Scaler, Flags};
use ff::util::frame::video::Video as Frame;
use ff::Rational;
use ffmpeg_next as ff;
use std::path::Path;

fn init() -> Result<(), String> {
    static INIT: std::sync::Once = std::sync::Once::new();
    INIT.call_once(|| {
        let _ = ff::init();
        ff::util::log::set_level(ff::util::log::Level::Error);
    });
    Ok(())
}

/// Copies a frame's first plane into tight RGB rows (FFmpeg pads each row to its stride).
fn tight_rgb(f: &Frame) -> Vec<u8> {
    let (w, h, stride) = (f.width() as usize, f.height() as usize, f.stride(0));
    let data = f.data(0);
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        out.extend_from_slice(&data[y * stride..y * stride + w * 3]);
    }
    out
}

/// A video file decoded front to back: each call gives the next frame's time (s) and RGB bytes.
pub struct VideoReader {
    input: ff::format::context::Input,
    stream: usize,
    time_base: f64,
    decoder: ff::decoder::Video,
    scaler: Option<Scaler>,
    flushed: bool,
    pub width: u32,
    pub height: u32,
    pub codec: String,
    path: String,
}

impl VideoReader {
    pub fn open(path: &Path) -> Result<Self, String> {
        init()?;
        let name = path.display().to_string();
        let input = ff::format::input(&path).map_err(|e| format!("{name}: cannot open as a video: {e}"))?;
        let st = input.streams().best(ff::media::Type::Video).ok_or_else(|| format!("{name}: has no video stream"))?;
        let stream = st.index();
        let time_base = f64::from(st.time_base());
        let ctx = ff::codec::context::Context::from_parameters(st.parameters()).map_err(|e| format!("{name}: {e}"))?;
        let decoder = ctx.decoder().video().map_err(|e| format!("{name}: no decoder for its video stream: {e}"))?;
        let codec = decoder.codec().map(|c| c.name().to_string()).unwrap_or_default();
        let (width, height) = (decoder.width(), decoder.height());
        Ok(Self { input, stream, time_base, decoder, scaler: None, flushed: false, width, height, codec, path: name })
    }

    fn receive(&mut self) -> Result<Option<(f64, Vec<u8>)>, String> {
        let mut frame = Frame::empty();
        if self.decoder.receive_frame(&mut frame).is_err() {
            return Ok(None);
        }
        let pts = frame.timestamp().or(frame.pts()).unwrap_or(0);
        if self.scaler.is_none() {
            let s =
                Scaler::get(frame.format(), frame.width(), frame.height(), Pixel::RGB24, frame.width(), frame.height(), Flags::BILINEAR)
                    .map_err(|e| format!("{}: {e}", self.path))?;
            self.scaler = Some(s);
        }
        let mut rgb = Frame::empty();
        self.scaler.as_mut().expect("set above").run(&frame, &mut rgb).map_err(|e| format!("{}: {e}", self.path))?;
        Ok(Some((pts as f64 * self.time_base, tight_rgb(&rgb))))
    }

    /// The next frame in presentation order, or None at the end of the file.
    pub fn next_frame(&mut self) -> Result<Option<(f64, Vec<u8>)>, String> {
        loop {
            if let Some(f) = self.receive()? {
                return Ok(Some(f));
            }
            if self.flushed {
                return Ok(None);
            }
            let mut packet = ff::Packet::empty();
            match packet.read(&mut self.input) {
                Ok(()) => {
                    if packet.stream() == self.stream {
                        self.decoder.send_packet(&packet).map_err(|e| format!("{}: corrupt video packet: {e}", self.path))?;
                    }
                }
                Err(ff::Error::Eof) => {
                    let _ = self.decoder.send_eof();
                    self.flushed = true;
                }
                Err(e) => return Err(format!("{}: {e}", self.path)),
            }
        }
    }
}

/// The codecs playfusion writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
pub enum VideoCodec {
    /// H.264 through x264: decodes everywhere, any even frame size.
    H264,
    /// AV1 through SVT-AV1, LeRobot's default (frames at least 64x64).
    Av1,
}

impl VideoCodec {
    fn encoder(self) -> &'static str {
        match self {
            Self::H264 => "libx264",
            Self::Av1 => "libsvtav1",
        }
    }

    /// The name LeRobot's info.json gives it (`video.codec`).
    pub fn lerobot_name(self) -> &'static str {
        match self {
            Self::H264 => "h264",
            Self::Av1 => "av1",
        }
    }
}

/// An MP4 being written frame by frame at `fps`, YUV 4:2:0, frame k at time k / fps.
pub struct VideoWriter {
    output: ff::format::context::Output,
    encoder: ff::encoder::Video,
    scaler: Scaler,
    rate: Rational,
    stream_tb: Rational,
    frames: i64,
    width: u32,
    height: u32,
    path: String,
}

impl VideoWriter {
    pub fn create(path: &Path, codec: VideoCodec, width: u32, height: u32, fps: i32, crf: u32) -> Result<Self, String> {
        init()?;
        let name = path.display().to_string();
        let e = |x: ff::Error| format!("{name}: {x}");
        if width % 2 == 1 || height % 2 == 1 {
            return Err(format!("{name}: {width}x{height} frames: YUV 4:2:0 video needs an even width and height"));
        }
        if codec == VideoCodec::Av1 && (width < 64 || height < 64) {
            return Err(format!("{name}: SVT-AV1 needs frames of at least 64x64, these are {width}x{height}: export with --vcodec h264"));
        }
        let mut output = ff::format::output(&path).map_err(e)?;
        let enc_codec = ff::encoder::find_by_name(codec.encoder())
            .ok_or_else(|| format!("{name}: this FFmpeg has no {} encoder (Debian's libavcodec has both)", codec.encoder()))?;
        let global_header = output.format().flags().contains(ff::format::Flags::GLOBAL_HEADER);
        let rate = Rational(1, fps);
        let mut enc = ff::codec::context::Context::new_with_codec(enc_codec).encoder().video().map_err(e)?;
        enc.set_width(width);
        enc.set_height(height);
        enc.set_format(Pixel::YUV420P);
        enc.set_time_base(rate);
        enc.set_frame_rate(Some(Rational(fps, 1)));
        enc.set_gop(2); // LeRobot's setting: a key frame every 2 frames, for random access while training
        enc.set_max_b_frames(0);
        if global_header {
            enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        opts.set("crf", &crf.to_string());
        if codec == VideoCodec::H264 {
            opts.set("preset", "medium");
        }
        let encoder = enc.open_with(opts).map_err(e)?;
        let mut stream = output.add_stream(enc_codec).map_err(e)?;
        stream.set_time_base(rate);
        stream.set_parameters(&encoder);
        output.write_header().map_err(e)?;
        let stream_tb = output.stream(0).map(|s| s.time_base()).unwrap_or(rate);
        let scaler = Scaler::get(Pixel::RGB24, width, height, Pixel::YUV420P, width, height, Flags::BILINEAR).map_err(e)?;
        Ok(Self { output, encoder, scaler, rate, stream_tb, frames: 0, width, height, path: name })
    }

    fn drain(&mut self) -> Result<(), String> {
        let mut packet = ff::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            // Every frame lasts 1/fps; without it the MP4's track ends at the last frame's start and
            // players (torchcodec among them) drop that frame.
            packet.set_duration(1);
            packet.rescale_ts(self.rate, self.stream_tb);
            packet.write_interleaved(&mut self.output).map_err(|x| format!("{}: {x}", self.path))?;
        }
        Ok(())
    }

    /// Appends one tight RGB frame (width x height x 3 bytes).
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), String> {
        let (w, h) = (self.width as usize, self.height as usize);
        if rgb.len() != w * h * 3 {
            return Err(format!("{}: frame of {} bytes, need {w}x{h}x3", self.path, rgb.len()));
        }
        let mut src = Frame::new(Pixel::RGB24, self.width, self.height);
        let stride = src.stride(0);
        for y in 0..h {
            src.data_mut(0)[y * stride..y * stride + w * 3].copy_from_slice(&rgb[y * w * 3..(y + 1) * w * 3]);
        }
        let mut yuv = Frame::empty();
        self.scaler.run(&src, &mut yuv).map_err(|x| format!("{}: {x}", self.path))?;
        yuv.set_pts(Some(self.frames));
        self.frames += 1;
        self.encoder.send_frame(&yuv).map_err(|x| format!("{}: {x}", self.path))?;
        self.drain()
    }

    pub fn frames(&self) -> i64 {
        self.frames
    }

    /// Flushes the encoder and writes the MP4 trailer.
    pub fn finish(mut self) -> Result<(), String> {
        self.encoder.send_eof().map_err(|x| format!("{}: {x}", self.path))?;
        self.drain()?;
        self.output.write_trailer().map_err(|x| format!("{}: {x}", self.path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn picture(k: usize, w: usize, h: usize) -> Vec<u8> {
        (0..h * w).flat_map(|i| [(i % w * 255 / w) as u8, (i / w * 255 / h) as u8, ((k * 20) % 256) as u8]).collect()
    }

    #[test]
    fn h264_frames_come_back_in_order_at_their_times_within_the_codec_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mp4");
        let mut w = VideoWriter::create(&path, VideoCodec::H264, 64, 48, 10, 18).unwrap();
        for k in 0..12 {
            w.push(&picture(k, 64, 48)).unwrap();
        }
        w.finish().unwrap();
        let mut r = VideoReader::open(&path).unwrap();
        assert_eq!((r.width, r.height, r.codec.as_str()), (64, 48, "h264"));
        let mut k = 0;
        while let Some((t, rgb)) = r.next_frame().unwrap() {
            assert!((t - k as f64 * 0.1).abs() < 1e-6, "frame {k} at {t} s");
            let err: f64 = rgb.iter().zip(picture(k, 64, 48)).map(|(&a, b)| (a as f64 - b as f64).abs()).sum::<f64>() / rgb.len() as f64;
            assert!(err < 6.0, "frame {k}: mean abs error {err}");
            k += 1;
        }
        assert_eq!(k, 12);
    }

    #[test]
    fn odd_sizes_and_small_av1_are_refused_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let e = VideoWriter::create(&dir.path().join("b.mp4"), VideoCodec::H264, 33, 32, 10, 23).err().unwrap();
        assert!(e.contains("even width and height"), "{e}");
        let e = VideoWriter::create(&dir.path().join("c.mp4"), VideoCodec::Av1, 32, 32, 10, 30).err().unwrap();
        assert!(e.contains("--vcodec h264"), "{e}");
        assert!(VideoReader::open(&dir.path().join("none.mp4")).is_err());
    }
}
