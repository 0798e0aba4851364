//! The MAVLink dialect as data: ArduPilot's `ardupilotmega.xml` (with `common.xml` and the rest
//! of its includes, the definitions the `mavlink` crate 0.21 is generated from), turned by
//! `build.rs` into a table of messages with their fields in wire order. `quadd convert` decodes
//! payloads and writes JSON and JSON Schemas from this table, so field names are exactly the
//! XML's (`type`, not the Rust binding's `mavtype`) and every message of the dialect is covered.

use std::sync::OnceLock;

use serde_json::{Map, Value, json};

/// C type of a MAVLink field (of one element, for arrays).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum CType {
    /// `uint8_t` (and `uint8_t_mavlink_version`).
    U8,
    /// `uint16_t`.
    U16,
    /// `uint32_t`.
    U32,
    /// `uint64_t`.
    U64,
    /// `int8_t`.
    I8,
    /// `int16_t`.
    I16,
    /// `int32_t`.
    I32,
    /// `int64_t`.
    I64,
    /// `char` (a `char[N]` is a string).
    Char,
    /// `float`.
    F32,
    /// `double`.
    F64,
}

impl CType {
    /// Bytes of one element on the wire.
    pub(crate) fn size(self) -> usize {
        match self {
            CType::U8 | CType::I8 | CType::Char => 1,
            CType::U16 | CType::I16 => 2,
            CType::U32 | CType::I32 | CType::F32 => 4,
            CType::U64 | CType::I64 | CType::F64 => 8,
        }
    }

    /// The C name, as in the XML.
    pub(crate) fn c_name(self) -> &'static str {
        match self {
            CType::U8 => "uint8_t",
            CType::U16 => "uint16_t",
            CType::U32 => "uint32_t",
            CType::U64 => "uint64_t",
            CType::I8 => "int8_t",
            CType::I16 => "int16_t",
            CType::I32 => "int32_t",
            CType::I64 => "int64_t",
            CType::Char => "char",
            CType::F32 => "float",
            CType::F64 => "double",
        }
    }

    /// The JSON Schema of one element.
    fn element_schema(self) -> Value {
        let int = |min: i128, max: i128| json!({"type": "integer", "minimum": min, "maximum": max});
        match self {
            CType::U8 => int(0, u8::MAX.into()),
            CType::U16 => int(0, u16::MAX.into()),
            CType::U32 => int(0, u32::MAX.into()),
            CType::U64 => int(0, u64::MAX.into()),
            CType::I8 => int(i8::MIN.into(), i8::MAX.into()),
            CType::I16 => int(i16::MIN.into(), i16::MAX.into()),
            CType::I32 => int(i32::MIN.into(), i32::MAX.into()),
            CType::I64 => int(i64::MIN.into(), i64::MAX.into()),
            CType::Char => json!({"type": "string", "maxLength": 1}),
            // NaN and ±inf (MAVLink's "unknown") are written as null.
            CType::F32 | CType::F64 => json!({"type": ["number", "null"]}),
        }
    }
}

/// One field of a message, in wire order.
#[derive(Debug)]
pub(crate) struct FieldDef {
    /// Name as in the XML.
    pub(crate) name: &'static str,
    /// `"name":`, the JSON key written before the value.
    pub(crate) key: &'static str,
    /// Element type.
    pub(crate) ty: CType,
    /// Elements (1 for a scalar; N for `T[N]` and `char[N]`).
    pub(crate) count: usize,
    /// `char` or `char[N]`: written as a string (up to the first NUL).
    pub(crate) string: bool,
    /// `T[N]` (not char): written as an array.
    pub(crate) array: bool,
    /// Byte offset in the payload.
    pub(crate) offset: usize,
    /// A MAVLink 2 extension field (after `<extensions/>`).
    pub(crate) extension: bool,
    /// The enum the values come from ("" when none).
    pub(crate) enum_name: &'static str,
    /// The XML description.
    pub(crate) description: &'static str,
}

/// One message of the dialect.
#[derive(Debug)]
pub(crate) struct MessageDef {
    /// Message id.
    pub(crate) id: u32,
    /// Name as in the XML (`ATTITUDE`).
    pub(crate) name: &'static str,
    /// CRC extra (seed of the checksum, from the field list).
    pub(crate) extra_crc: u8,
    /// Payload bytes without extension fields (MAVLink 1 length).
    pub(crate) base_len: usize,
    /// Payload bytes with extension fields (longest MAVLink 2 payload).
    pub(crate) len: usize,
    /// The XML description.
    pub(crate) description: &'static str,
    /// Fields in wire order.
    pub(crate) fields: &'static [FieldDef],
}

include!(concat!(env!("OUT_DIR"), "/dialect.rs"));

/// Index into [`MESSAGES`] by message id (`u16::MAX`: unknown), ids below 2¹⁶.
fn index() -> &'static [u16] {
    static INDEX: OnceLock<Vec<u16>> = OnceLock::new();
    INDEX.get_or_init(|| {
        let mut v = vec![u16::MAX; 1 << 16];
        for (i, m) in MESSAGES.iter().enumerate() {
            if let Some(slot) = v.get_mut(m.id as usize) {
                *slot = u16::try_from(i).unwrap_or(u16::MAX);
            }
        }
        v
    })
}

/// The message with id `id`, if the dialect has it.
pub(crate) fn message(id: u32) -> Option<&'static MessageDef> {
    let i = *index().get(id as usize)?;
    MESSAGES.get(usize::from(i))
}

/// Index of message `id` in [`MESSAGES`] (for per-message tables).
pub(crate) fn message_index(id: u32) -> Option<usize> {
    let i = *index().get(id as usize)?;
    (i != u16::MAX).then_some(usize::from(i))
}

/// Properties every converted message carries besides its fields: the frame header.
pub(crate) const HEADER_KEYS: [(&str, &str, u64); 4] = [
    ("_sysid", "sender system id (frame header)", 255),
    ("_compid", "sender component id (frame header)", 255),
    ("_seq", "frame sequence number (frame header)", 255),
    ("_mavlink", "protocol version of the frame: 1 or 2", 2),
];

/// The JSON Schema (draft 2020-12) of `m` as `quadd convert` writes it: the header keys, then
/// every field under its XML name with its C type's range, array length, enum and description.
pub(crate) fn schema(m: &MessageDef) -> Value {
    let mut props = Map::new();
    let mut required = Vec::new();
    for (k, desc, max) in HEADER_KEYS {
        props.insert(
            k.into(),
            json!({"type": "integer", "minimum": 0, "maximum": max, "description": desc}),
        );
        required.push(Value::from(k));
    }
    for f in m.fields {
        let mut s = if f.string {
            json!({"type": "string", "maxLength": f.count})
        } else if f.array {
            json!({"type": "array", "items": f.ty.element_schema(),
                   "minItems": f.count, "maxItems": f.count})
        } else {
            f.ty.element_schema()
        };
        if let Some(o) = s.as_object_mut() {
            let mut desc = f.description.to_string();
            if !f.enum_name.is_empty() {
                desc = format!("{desc} (enum {})", f.enum_name);
            }
            if f.extension {
                desc += " (MAVLink 2 extension: 0 when the sender did not send it)";
            }
            o.insert("description".into(), desc.into());
            let ty = if f.count > 1 || f.array {
                format!("{}[{}]", f.ty.c_name(), f.count)
            } else {
                f.ty.c_name().to_string()
            };
            o.insert("x-mavlink-type".into(), ty.into());
        }
        props.insert(f.name.into(), s);
        required.push(Value::from(f.name));
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": format!("mavlink.{}", m.name),
        "description": format!("MAVLink message {} (id {}, ardupilotmega dialect): {}", m.name, m.id, m.description),
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::{Message, MessageData};
    use quadd_link::MavMessage;
    use quadd_link::dialect::{ATTITUDE_DATA, HEARTBEAT_DATA, LANDING_TARGET_DATA};

    #[test]
    fn table_agrees_with_the_mavlink_crate_on_every_message() {
        // GIVEN every message id the mavlink crate's ardupilotmega binding knows
        let mut crate_ids = Vec::new();
        for id in 0..65_536u32 {
            if let Some(m) = MavMessage::default_message_from_id(id) {
                crate_ids.push(id);
                // THEN our table has it with the same name, CRC extra and full payload length
                let def = message(id).unwrap_or_else(|| panic!("id {id} missing"));
                assert_eq!(def.name, m.message_name(), "id {id}");
                assert_eq!(def.extra_crc, MavMessage::extra_crc(id), "{}", def.name);
                let mut buf = [0u8; 255];
                let n = m.ser(mavlink::MavlinkVersion::V1, &mut buf);
                assert_eq!(def.base_len, n, "{} MAVLink 1 length", def.name);
            }
        }
        // and no more.
        let ours: Vec<u32> = MESSAGES.iter().map(|m| m.id).collect();
        assert_eq!(ours, crate_ids);
        assert_eq!(
            message(ATTITUDE_DATA::ID).unwrap().len,
            ATTITUDE_DATA::ENCODED_LEN
        );
        assert_eq!(
            message(LANDING_TARGET_DATA::ID).unwrap().len,
            LANDING_TARGET_DATA::ENCODED_LEN
        );
    }

    #[test]
    fn field_names_are_the_xml_names_in_wire_order() {
        let hb = message(HEARTBEAT_DATA::ID).unwrap();
        let names: Vec<_> = hb.fields.iter().map(|f| f.name).collect();
        // uint32 first (wire order), then the uint8 fields in XML order; `type`, not `mavtype`.
        assert_eq!(
            names,
            [
                "custom_mode",
                "type",
                "autopilot",
                "base_mode",
                "system_status",
                "mavlink_version"
            ]
        );
        let lt = message(LANDING_TARGET_DATA::ID).unwrap();
        let q = lt.fields.iter().find(|f| f.name == "q").unwrap();
        assert!(q.extension && q.array && q.count == 4 && q.ty == CType::F32);
        assert_eq!(lt.fields.last().unwrap().offset + 1, lt.len);
    }
}
