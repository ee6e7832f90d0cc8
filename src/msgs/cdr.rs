//! Decoding one recorded message: the 4-byte CDR encapsulation header (little- or big-endian plain
//! CDR), then the payload through serde into the message structs of `ros::messages`.

use serde::de::DeserializeOwned;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CdrError {
    #[error("message of {0} bytes is shorter than the CDR encapsulation header")]
    Short(usize),
    #[error("encapsulation {0:#04x}{1:02x} is not plain CDR")]
    Encapsulation(u8, u8),
    #[error("payload does not decode as {type_name}: {reason}")]
    Payload { type_name: &'static str, reason: String },
}

pub fn decode<T: DeserializeOwned>(data: &[u8]) -> Result<T, CdrError> {
    if data.len() < 4 {
        return Err(CdrError::Short(data.len()));
    }
    let payload = &data[4..];
    let type_name = std::any::type_name::<T>();
    let r = match (data[0], data[1]) {
        (0x00, 0x01) => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(payload),
        (0x00, 0x00) => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(payload),
        (a, b) => return Err(CdrError::Encapsulation(a, b)),
    };
    r.map(|(v, _)| v).map_err(|e| CdrError::Payload { type_name, reason: e.to_string() })
}
