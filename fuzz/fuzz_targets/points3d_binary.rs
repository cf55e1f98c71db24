//! points3D.bin: parsing never panics, and whatever parses is written and read back unchanged.
#![no_main]
use libfuzzer_sys::fuzz_target;
use planeforge_colmap::binary;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let input = data;
    let path = Path::new("points3D.bin");
    if let Ok(parsed) = binary::parse_points3d_binary(input, path) {
        // Values that cannot be written (e.g. names with Unicode whitespace in text) are refused
        // with an error; everything else must survive the trip.
        if let Ok(written) = binary::points3d_to_binary(&parsed) {
            let again = binary::parse_points3d_binary(&written, path).expect("re-parse of written output");
            assert_eq!(again, parsed);
        }
    }
});
