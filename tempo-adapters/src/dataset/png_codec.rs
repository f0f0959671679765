//! PNG bytes for the image column (LeRobot embeds each frame as a PNG file's bytes).

use std::path::Path;

use tempo_core::{Image, Result};

use super::io::file_error;

/// Encodes an 8-bit grey, grey+alpha, RGB or RGBA image as PNG.
pub fn encode(image: &Image, path: &Path) -> Result<Vec<u8>> {
    let color = match image.channels {
        1 => png::ColorType::Grayscale,
        2 => png::ColorType::GrayscaleAlpha,
        3 => png::ColorType::Rgb,
        4 => png::ColorType::Rgba,
        c => return Err(file_error("png", path, format!("cannot encode an image with {c} channels"))),
    };
    let (w, h) = (
        u32::try_from(image.width).map_err(|e| file_error("png", path, e))?,
        u32::try_from(image.height).map_err(|e| file_error("png", path, e))?,
    );
    let mut out = Vec::with_capacity(image.data.len() / 2 + 64);
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut writer = enc.write_header().map_err(|e| file_error("png", path, e))?;
        writer.write_image_data(&image.data).map_err(|e| file_error("png", path, e))?;
        writer.finish().map_err(|e| file_error("png", path, e))?;
    }
    Ok(out)
}

/// Decodes PNG bytes into an 8-bit image (palette images are expanded, 16-bit ones reduced to 8).
/// `path` and `row` name the frame in errors.
pub fn decode(bytes: &[u8], path: &Path, row: usize) -> Result<Image> {
    let fail = |e: png::DecodingError| file_error("png", path, format!("image of row {row}: {e}"));
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(fail)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| file_error("png", path, format!("image of row {row} is too large to decode")))?;
    let mut data = vec![0; size];
    let info = reader.next_frame(&mut data).map_err(fail)?;
    data.truncate(info.buffer_size());
    Ok(Image {
        width: info.width as usize,
        height: info.height as usize,
        channels: info.color_type.samples(),
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb_round_trips() {
        let image = Image { width: 3, height: 2, channels: 3, data: (0..18).map(|v| v * 13).collect() };
        let bytes = encode(&image, Path::new("x")).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert_eq!(decode(&bytes, Path::new("x"), 0).unwrap(), image);
    }

    #[test]
    fn garbage_names_the_file_and_row() {
        let err = decode(b"not a png", Path::new("data/file-000.parquet"), 4).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("data/file-000.parquet") && msg.contains("row 4"), "{msg}");
    }
}
