//! Dense `.bin` maps: parsing never panics, and a parsed map is written and read back bit for bit.
#![no_main]
use libfuzzer_sys::fuzz_target;
use planeforge_colmap::DenseMap;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("depth.bin");
    if let Ok(map) = DenseMap::from_bytes(data, path) {
        assert_eq!(map.data.len(), map.width * map.height * map.channels);
        let again = DenseMap::from_bytes(&map.to_bytes(), path).expect("re-parse of written map");
        assert_eq!((again.width, again.height, again.channels), (map.width, map.height, map.channels));
        assert!(again.data.iter().zip(&map.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
});
