//! Ink masks exported as PNG images.

use crate::error::{Error, Result};
use crate::ink::InkMask;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

impl InkMask {
    /// Encodes the mask as an 8-bit greyscale PNG: ink black (0) on white (255), one image
    /// pixel per mask pixel, the surface's +y axis up (the image's first row is the mask's last),
    /// +x to the right, so the image reads as the board seen from the front.
    pub fn write_png<W: Write>(&self, writer: W) -> Result<()> {
        let fail = |e: png::EncodingError| Error::Write {
            path: "ink mask PNG".to_owned(),
            reason: e.to_string(),
        };
        let width = u32::try_from(self.width_px).map_err(|_| Error::InvalidParameter {
            field: "ink mask width".to_owned(),
            reason: format!("{} px does not fit a PNG", self.width_px),
        })?;
        let height = u32::try_from(self.height_px).map_err(|_| Error::InvalidParameter {
            field: "ink mask height".to_owned(),
            reason: format!("{} px does not fit a PNG", self.height_px),
        })?;
        let mut encoder = png::Encoder::new(writer, width, height);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Eight);
        let mut png = encoder.write_header().map_err(fail)?;
        let pixels: Vec<u8> = (0..self.height_px)
            .rev()
            .flat_map(|row| {
                (0..self.width_px).map(move |col| if self.get(col, row) { 0 } else { 255 })
            })
            .collect();
        png.write_image_data(&pixels).map_err(fail)?;
        png.finish().map_err(fail)
    }

    /// [`InkMask::write_png`] to a file; errors name the file.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let named = |reason: String| Error::Write {
            path: path.display().to_string(),
            reason,
        };
        let file = File::create(path).map_err(|e| named(e.to_string()))?;
        let mut out = BufWriter::new(file);
        self.write_png(&mut out).map_err(|e| named(e.to_string()))?;
        out.flush().map_err(|e| named(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_holds_the_mask_with_y_up() {
        let mut mask = InkMask::new([0.004, 0.003], 0.001);
        // Pixel (col 1, row 0) is at the surface's -y edge: the image's bottom row.
        mask.data[1] = true;
        let mut bytes = Vec::new();
        mask.write_png(&mut bytes).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (4, 3));
        assert_eq!(info.color_type, png::ColorType::Grayscale);
        let image = &buf[..info.buffer_size()];
        let expected: Vec<u8> = [
            [255, 255, 255, 255],
            [255, 255, 255, 255],
            [255, 0, 255, 255],
        ]
        .concat();
        assert_eq!(image, expected.as_slice());
    }

    #[test]
    fn unwritable_path_is_named() {
        let mask = InkMask::new([0.002, 0.002], 0.001);
        let err = mask
            .save_png("/nonexistent-dir/ink.png")
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent-dir/ink.png"), "{err}");
    }
}
