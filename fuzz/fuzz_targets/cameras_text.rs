//! cameras.txt: parsing never panics, and whatever parses is written and read back unchanged.
#![no_main]
use libfuzzer_sys::fuzz_target;
use planeforge_colmap::text;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let owned = String::from_utf8_lossy(data);
    let input: &str = &owned;
    let path = Path::new("cameras.txt");
    if let Ok(parsed) = text::parse_cameras_text(input, path) {
        // Values that cannot be written (e.g. names with Unicode whitespace in text) are refused
        // with an error; everything else must survive the trip.
        if let Ok(written) = text::cameras_to_text(&parsed) {
            let again = text::parse_cameras_text(&written, path).expect("re-parse of written output");
            assert_eq!(again, parsed);
        }
    }
});
