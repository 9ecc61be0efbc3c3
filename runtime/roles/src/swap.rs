//! The swap service's wire form: a behaviour and its parameters in a
//! [`SwapRequest`] (what `tonus swap` sends, `HostStatus::active` reports,
//! and the supervisor re-applies to a restarted behaviour host).

use tonus_messages::{SwapRequest, read_str, write_str};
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
    if entries.len() > tonus_messages::MAX_SWAP_PARAMS {
        return Err(format!(
            "at most {} parameters per swap",
            tonus_messages::MAX_SWAP_PARAMS
        ));
    }
    for (slot, (k, v)) in r.entries.iter_mut().zip(entries) {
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
    r.count = entries.len() as u32;
    r.reload = reload as u32;
    Ok(r)
}

/// The behaviour a request names, and its parameters.
pub fn request_entries(request: &SwapRequest) -> (String, Vec<(String, Value)>) {
    (read_str(&request.behaviour), entries_of(request))
}

/// The parameters of a request.
pub fn entries_of(request: &SwapRequest) -> Vec<(String, Value)> {
    request.entries[..(request.count as usize).min(request.entries.len())]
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
