//! Binary little-endian PLY writer for coloured triangle meshes (MeshLab, CloudCompare, Blender).
//! Written by hand: the format is a text header plus packed records, and the maintained PLY crate
//! is only needed to read it back in tests.
//!
//! Vertex: x, y, z (float), red, green, blue (uchar). Face: vertex_indices (uchar count + int),
//! plane_id (int, −1 for camera frusta), camera (int, frame index for frusta, −1 for planes).

#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    pub colours: Vec<[u8; 3]>,
    pub faces: Vec<Face>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Face {
    pub v: [u32; 3],
    pub plane_id: i32,
    pub camera: i32,
}

impl Mesh {
    pub fn add_vertex(&mut self, p: [f32; 3], c: [u8; 3]) -> u32 {
        self.vertices.push(p);
        self.colours.push(c);
        (self.vertices.len() - 1) as u32
    }

    pub fn to_ply(&self, comment: &str) -> Vec<u8> {
        let comment: String = comment.chars().filter(|c| *c != '\n' && *c != '\r').collect();
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {}\nproperty float x\n\
             property float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
             element face {}\nproperty list uchar int vertex_indices\nproperty int plane_id\nproperty int camera\n\
             end_header\n",
            self.vertices.len(),
            self.faces.len()
        );
        let mut out = header.into_bytes();
        out.reserve(self.vertices.len() * 15 + self.faces.len() * 21);
        for (p, c) in self.vertices.iter().zip(&self.colours) {
            for x in p {
                out.extend_from_slice(&x.to_le_bytes());
            }
            out.extend_from_slice(c);
        }
        for f in &self.faces {
            out.push(3);
            for i in f.v {
                out.extend_from_slice(&(i as i32).to_le_bytes());
            }
            out.extend_from_slice(&f.plane_id.to_le_bytes());
            out.extend_from_slice(&f.camera.to_le_bytes());
        }
        out
    }
}
