//! Opening a safetensors file with an error that names what is wrong: the
//! crate's own error says "invalid shape, data type, or offset for tensor"
//! without saying which; this finds the tensor and the mismatch.

use safetensors::SafeTensors;

/// The file's tensors, or a message naming the offending tensor.
pub fn deserialize(bytes: &[u8]) -> Result<SafeTensors<'_>, String> {
    SafeTensors::deserialize(bytes).map_err(|e| match diagnose(bytes) {
        Some(why) => why,
        None => e.to_string(),
    })
}

/// The header (its length and metadata), with the same diagnosis.
pub fn read_metadata(bytes: &[u8]) -> Result<(usize, safetensors::tensor::Metadata), String> {
    SafeTensors::read_metadata(bytes).map_err(|e| match diagnose(bytes) {
        Some(why) => why,
        None => e.to_string(),
    })
}

/// The first tensor whose shape and data type disagree with its byte range.
fn diagnose(bytes: &[u8]) -> Option<String> {
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    let header: serde_json::Value =
        serde_json::from_slice(bytes.get(8..8usize.checked_add(n)?)?).ok()?;
    let data = bytes.len() - 8 - n;
    for (name, t) in header.as_object()? {
        if name == "__metadata__" {
            continue;
        }
        let shape: Vec<u64> = t["shape"]
            .as_array()?
            .iter()
            .filter_map(|d| d.as_u64())
            .collect();
        let dtype = t["dtype"].as_str().unwrap_or("?");
        let offsets: Vec<u64> = t["data_offsets"]
            .as_array()?
            .iter()
            .filter_map(|d| d.as_u64())
            .collect();
        let [start, end] = offsets[..] else {
            return Some(format!("tensor {name:?}: data_offsets is not [start, end]"));
        };
        let width = match dtype {
            "F64" | "I64" | "U64" => 8,
            "F32" | "I32" | "U32" => 4,
            "F16" | "BF16" | "I16" | "U16" => 2,
            "I8" | "U8" | "BOOL" => 1,
            _ => continue,
        };
        let wanted = shape.iter().product::<u64>() * width;
        if end < start || end - start != wanted {
            return Some(format!(
                "tensor {name:?}: shape {shape:?} of {dtype} needs {wanted} bytes, but its data_offsets [{start}, {end}] hold {}",
                end.saturating_sub(start)
            ));
        }
        if end as usize > data {
            return Some(format!(
                "tensor {name:?}: data_offsets end at byte {end}, past the {data} bytes of data (a truncated file?)"
            ));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrong_shape_is_reported_with_the_tensors_name() {
        let a = [1.0f32; 6];
        let b = [2.0f32; 4];
        let views = [
            (
                "a",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![2, 3],
                    bytemuck::cast_slice(&a),
                )
                .unwrap(),
            ),
            (
                "b",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![4],
                    bytemuck::cast_slice(&b),
                )
                .unwrap(),
            ),
        ];
        let bytes = safetensors::serialize(views, None).unwrap();
        assert!(deserialize(&bytes).is_ok());
        // Flip one digit of b's shape in the header (same length, so the
        // offsets stay valid JSON).
        let text = String::from_utf8_lossy(&bytes).replace("\"shape\":[4]", "\"shape\":[5]");
        let Err(err) = deserialize(text.as_bytes()) else {
            panic!("a wrong shape was accepted")
        };
        assert!(
            err.contains("\"b\"") && err.contains("[5]") && err.contains("20 bytes"),
            "{err}"
        );
        // A file cut short names the tensor that runs past the end.
        let Err(err) = deserialize(&bytes[..bytes.len() - 4]) else {
            panic!("a truncated file was accepted")
        };
        assert!(err.contains("past") || err.contains("\"b\""), "{err}");
    }
}
