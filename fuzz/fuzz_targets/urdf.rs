//! A URDF (with an optional side file after a `\0`): a robot or an error naming what is wrong,
//! never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (urdf, side) = match text.split_once('\0') {
        Some((u, s)) => (u, Some(s)),
        None => (text, None),
    };
    let _ = armplan::robot::Robot::from_urdf_str("fuzz.urdf", urdf, side);
});
