//! The swap service's wire form: a behaviour and its parameters in a
//! [`SwapRequest`] (what `tonus swap` sends, `HostStatus::active` reports,
//! and the supervisor re-applies to a restarted behaviour host).

use tonus_messages::{ParamEntry, SwapRequest, read_str, write_str};
use tonus_plugin::Value;

/// Encodes a behaviour and its parameters as a swap request (what `tonus swap`
/// sends and `HostStatus::active` reports).
pub fn swap_request(
    behaviour: &str,
    entries: &[(String, Value)],
    reload: bool,
) -> Result<SwapRequest, String> {
    let mut r = SwapRequest::default();
    if behaviour.len() >= r.behaviour.len() {
        return Err(format!(
            "behaviour name or path longer than {} bytes",
            r.behaviour.len() - 1
        ));
    }
    write_str(&mut r.behaviour, behaviour);
    r.count = write_entries(&mut r.entries, entries)?;
    r.reload = reload as u32;
    Ok(r)
}

/// The behaviour a request names, and its parameters.
pub fn request_entries(request: &SwapRequest) -> (String, Vec<(String, Value)>) {
    (read_str(&request.behaviour), entries_of(request))
}

/// Writes `entries` into `slots`; their count, or why they do not fit.
pub fn write_entries(slots: &mut [ParamEntry], entries: &[(String, Value)]) -> Result<u32, String> {
    if entries.len() > slots.len() {
        return Err(format!("at most {} parameters per swap", slots.len()));
    }
    for (slot, (k, v)) in slots.iter_mut().zip(entries) {
        if k.len() >= slot.key.len() {
            return Err(format!(
                "parameter name `{k}` is longer than {} bytes",
                slot.key.len() - 1
            ));
        }
        write_str(&mut slot.key, k);
        match v {
            Value::Number(n) => slot.number = *n,
            Value::Text(t) => {
                if t.len() >= slot.text.len() {
                    return Err(format!(
                        "`{k}` = {t:?} is longer than {} bytes",
                        slot.text.len() - 1
                    ));
                }
                write_str(&mut slot.text, t);
                slot.is_text = 1;
            }
        }
    }
    Ok(entries.len() as u32)
}

/// The parameters of a request.
pub fn entries_of(request: &SwapRequest) -> Vec<(String, Value)> {
    read_entries(&request.entries, request.count)
}

/// The first `count` of `slots`, as entries.
pub fn read_entries(slots: &[ParamEntry], count: u32) -> Vec<(String, Value)> {
    slots[..(count as usize).min(slots.len())]
        .iter()
        .map(|e| {
            let key = read_str(&e.key);
            let value = if e.is_text != 0 {
                Value::Text(read_str(&e.text))
            } else {
                Value::Number(e.number)
            };
            (key, value)
        })
        .collect()
}
