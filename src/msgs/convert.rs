//! Checks and converts incoming ROS messages into plain observation data: images to the model's RGB
//! size, joint states to policy order by name, instructions to clean text. Every refusal says why.

use crate::msgs::messages::{Image, JointState};
use image::{imageops, ImageBuffer, Rgb};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("image encoding '{0}' is not supported (rgb8, bgr8, mono8)")]
    Encoding(String),
    #[error("image is {width}x{height}: empty")]
    EmptyImage { width: u32, height: u32 },
    #[error("image step {step} is less than width {width} x {channels} channels")]
    Step { step: u32, width: u32, channels: u32 },
    #[error("image is {width}x{height}: more than the {max_pixels}-pixel cap (max_image_pixels)")]
    TooLarge { width: u32, height: u32, max_pixels: u64 },
    #[error("image data has {got} bytes, step {step} x height {height} needs {need}")]
    Truncated { got: usize, step: u32, height: u32, need: usize },
    #[error("joint state has {names} names but {positions} positions")]
    Lengths { names: usize, positions: usize },
    #[error("joint state has {names} names but {what} has {got} entries")]
    OptionalLengths { names: usize, what: &'static str, got: usize },
    #[error("joint state names '{0}' more than once")]
    DuplicateJoint(String),
    #[error("joint state lacks joint '{0}'")]
    MissingJoint(String),
    #[error("joint state position of '{0}' is not finite")]
    NotFinite(String),
    #[error("instruction is {0} bytes, more than the {1}-byte limit")]
    InstructionTooLong(usize, usize),
    #[error("instruction contains control character U+{0:04X}")]
    ControlCharacter(u32),
}

/// The default of `max_image_pixels`: 4096 x 4096, well above any camera a policy is trained on.
pub const DEFAULT_MAX_IMAGE_PIXELS: u64 = 4096 * 4096;

/// Converts an image message to `width` x `height` RGB bytes. Dimensions, `step` and length are checked
/// (with overflow-checked arithmetic, against `max_pixels`) before anything is allocated or decoded.
pub fn image_to_rgb(msg: &Image, width: u32, height: u32, max_pixels: u64) -> Result<Vec<u8>, InputError> {
    let channels = match msg.encoding.as_str() {
        "rgb8" | "bgr8" => 3u32,
        "mono8" => 1,
        other => return Err(InputError::Encoding(other.to_string())),
    };
    if msg.width == 0 || msg.height == 0 {
        return Err(InputError::EmptyImage { width: msg.width, height: msg.height });
    }
    let pixels = u64::from(msg.width) * u64::from(msg.height); // u32 x u32 always fits u64
    if pixels > max_pixels {
        return Err(InputError::TooLarge { width: msg.width, height: msg.height, max_pixels });
    }
    let row_bytes = u64::from(msg.width) * u64::from(channels);
    if u64::from(msg.step) < row_bytes {
        return Err(InputError::Step { step: msg.step, width: msg.width, channels });
    }
    let need = u64::from(msg.step) * u64::from(msg.height);
    if (msg.data.len() as u64) < need {
        return Err(InputError::Truncated { got: msg.data.len(), step: msg.step, height: msg.height, need: need as usize });
    }
    // Bounded by max_pixels above, so these fit usize.
    let mut rgb = Vec::with_capacity(pixels as usize * 3);
    for row in msg.data.chunks(msg.step as usize).take(msg.height as usize) {
        let row = &row[..row_bytes as usize];
        match msg.encoding.as_str() {
            "rgb8" => rgb.extend_from_slice(row),
            "bgr8" => row.chunks_exact(3).for_each(|p| rgb.extend_from_slice(&[p[2], p[1], p[0]])),
            _ => row.iter().for_each(|&g| rgb.extend_from_slice(&[g, g, g])),
        }
    }
    if msg.width == width && msg.height == height {
        return Ok(rgb);
    }
    let img: ImageBuffer<Rgb<u8>, Vec<u8>> = ImageBuffer::from_raw(msg.width, msg.height, rgb).expect("sized above");
    Ok(imageops::resize(&img, width, height, imageops::FilterType::Triangle).into_raw())
}

/// Picks `arm` joints (in that order) and sums `gripper` finger positions into the width.
pub fn joint_state_to_state(msg: &JointState, arm: &[String], gripper: &[String]) -> Result<Vec<f64>, InputError> {
    let n = msg.name.len();
    if msg.position.len() != n {
        return Err(InputError::Lengths { names: n, positions: msg.position.len() });
    }
    for (what, v) in [("velocity", &msg.velocity), ("effort", &msg.effort)] {
        if !v.is_empty() && v.len() != n {
            return Err(InputError::OptionalLengths { names: n, what, got: v.len() });
        }
    }
    for (k, name) in msg.name.iter().enumerate() {
        if msg.name[..k].contains(name) {
            return Err(InputError::DuplicateJoint(name.clone()));
        }
    }
    let position = |name: &String| -> Result<f64, InputError> {
        let i = msg.name.iter().position(|m| m == name).ok_or_else(|| InputError::MissingJoint(name.clone()))?;
        let q = msg.position[i];
        if q.is_finite() {
            Ok(q)
        } else {
            Err(InputError::NotFinite(name.clone()))
        }
    };
    let mut state = arm.iter().map(position).collect::<Result<Vec<_>, _>>()?;
    let width = gripper.iter().map(position).sum::<Result<f64, _>>()?;
    state.push(width);
    Ok(state)
}

/// Accepts an instruction as sent (`ros2 topic pub`), trimmed; refuses oversize or control characters.
pub fn clean_instruction(text: &str, max_bytes: usize) -> Result<String, InputError> {
    if text.len() > max_bytes {
        return Err(InputError::InstructionTooLong(text.len(), max_bytes));
    }
    if let Some(c) = text.chars().find(|c| c.is_control() && *c != '\t' && *c != '\n') {
        return Err(InputError::ControlCharacter(c as u32));
    }
    Ok(text.trim().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::messages::Header;
    use ros2_client::builtin_interfaces::Time;

    const CAP: u64 = 4096 * 4096;

    fn image(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> Image {
        Image { header: Header::at(Time::ZERO), height: h, width: w, encoding: encoding.into(), is_bigendian: 0, step, data }
    }

    #[test]
    fn converts_bgr_and_mono_and_resizes() {
        let bgr = image("bgr8", 1, 1, 3, vec![1, 2, 3]);
        assert_eq!(image_to_rgb(&bgr, 1, 1, CAP).unwrap(), vec![3, 2, 1]);
        let mono = image("mono8", 2, 1, 4, vec![7, 9, 0, 0]);
        assert_eq!(image_to_rgb(&mono, 2, 1, CAP).unwrap(), vec![7, 7, 7, 9, 9, 9]);
        let big = image("rgb8", 8, 8, 24, vec![100; 192]);
        assert_eq!(image_to_rgb(&big, 4, 4, CAP).unwrap(), vec![100; 48]);
    }

    #[test]
    fn bad_images_are_named() {
        assert_eq!(image_to_rgb(&image("rgba16", 1, 1, 8, vec![0; 8]), 1, 1, CAP), Err(InputError::Encoding("rgba16".into())));
        assert!(matches!(image_to_rgb(&image("rgb8", 4, 4, 12, vec![0; 20]), 4, 4, CAP), Err(InputError::Truncated { .. })));
        assert!(matches!(image_to_rgb(&image("rgb8", 4, 4, 5, vec![0; 80]), 4, 4, CAP), Err(InputError::Step { .. })));
        // A 20000 x 20000 frame is refused from its header, before its (absent) data is looked at; so is
        // one whose width x channels would overflow 32 bits.
        assert!(matches!(image_to_rgb(&image("rgb8", 20_000, 20_000, 60_000, vec![]), 4, 4, CAP), Err(InputError::TooLarge { .. })));
        assert!(matches!(image_to_rgb(&image("rgb8", u32::MAX, 1, u32::MAX, vec![]), 4, 4, u64::MAX), Err(InputError::Step { .. })));
    }

    #[test]
    fn joint_states_map_by_name() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let msg = JointState {
            header: Header::at(Time::ZERO),
            name: names(&["f2", "b", "a", "f1", "extra"]),
            position: vec![0.01, 2.0, 1.0, 0.02, 9.0],
            velocity: vec![],
            effort: vec![],
        };
        assert_eq!(joint_state_to_state(&msg, &names(&["a", "b"]), &names(&["f1", "f2"])).unwrap(), vec![1.0, 2.0, 0.03]);
        assert_eq!(joint_state_to_state(&msg, &names(&["a", "c"]), &[]), Err(InputError::MissingJoint("c".into())));
        let mut nan = msg.clone();
        nan.position[2] = f64::NAN;
        assert_eq!(joint_state_to_state(&nan, &names(&["a"]), &[]), Err(InputError::NotFinite("a".into())));
        let mut twice = msg.clone();
        twice.name[4] = "a".into();
        assert_eq!(joint_state_to_state(&twice, &names(&["a"]), &[]), Err(InputError::DuplicateJoint("a".into())));
        let mut short = msg;
        short.position.pop();
        assert!(matches!(joint_state_to_state(&short, &names(&["a"]), &[]), Err(InputError::Lengths { .. })));
    }

    #[test]
    fn instructions_are_checked() {
        assert_eq!(clean_instruction("  open the microwave ", 100).unwrap(), "open the microwave");
        assert_eq!(clean_instruction("a\u{1b}[31m", 100), Err(InputError::ControlCharacter(0x1b)));
        assert!(matches!(clean_instruction(&"x".repeat(1000), 100), Err(InputError::InstructionTooLong(1000, 100))));
    }
}
