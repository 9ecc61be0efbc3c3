//! Headless Chromium driven over the DevTools protocol (a WebSocket of JSON
//! commands), to test the station's page as a person uses it: load it,
//! click, type, read what it shows, take a screenshot.

use base64::Engine;
use std::io::BufRead;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// Where Chromium is: `TONUS_CHROMIUM`, else Debian's `/usr/bin/chromium`.
/// A test that needs it fails, saying how to install it, when it is missing.
pub fn chromium() -> PathBuf {
    let path = std::env::var_os("TONUS_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    assert!(
        path.exists(),
        "headless Chromium is missing ({}): run scripts/setup-tools (it installs Debian's \
         `chromium` package: apt-get install chromium), or set TONUS_CHROMIUM",
        path.display()
    );
    path
}

/// One browser with one page.
pub struct Browser {
    child: Child,
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    session: String,
    next: u64,
    profile: PathBuf,
}

impl Browser {
    /// Starts headless Chromium with a fresh profile, a 1400×1600 window.
    pub fn launch(scratch: &Path) -> Self {
        let profile = scratch.join("chromium-profile");
        std::fs::create_dir_all(&profile).unwrap();
        let mut child = Command::new(chromium())
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--remote-debugging-port=0",
                "--window-size=1400,1600",
                "--hide-scrollbars",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starting chromium");
        // It prints the browser's DevTools address on stderr.
        let err = child.stderr.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("DevTools listening on ") {
                    let _ = tx.send(url.trim().to_string());
                }
            }
        });
        let url = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("chromium printed no DevTools address within 30 s");
        let (ws, _) = tungstenite::connect(url.as_str()).expect("connecting to chromium");
        if let MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        }
        let mut b = Self {
            child,
            ws,
            session: String::new(),
            next: 0,
            profile,
        };
        let target = b.call(
            "Target.createTarget",
            serde_json::json!({ "url": "about:blank" }),
        );
        let id = target["targetId"].as_str().unwrap().to_string();
        let attached = b.call(
            "Target.attachToTarget",
            serde_json::json!({ "targetId": id, "flatten": true }),
        );
        b.session = attached["sessionId"].as_str().unwrap().to_string();
        b
    }

    /// One DevTools command; its result (events in between are skipped).
    pub fn call(&mut self, method: &str, params: serde_json::Value) -> serde_json::Value {
        self.next += 1;
        let id = self.next;
        let mut msg = serde_json::json!({ "id": id, "method": method, "params": params });
        if !self.session.is_empty() {
            msg["sessionId"] = self.session.clone().into();
        }
        self.ws.send(Message::Text(msg.to_string().into())).unwrap();
        loop {
            let m = self.ws.read().unwrap_or_else(|e| panic!("{method}: {e}"));
            let Message::Text(t) = m else { continue };
            let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
            if v["id"] == id {
                assert!(v["error"].is_null(), "{method}: {}", v["error"]);
                return v["result"].clone();
            }
        }
    }

    /// Evaluates `js` in the page (awaiting a promise); its value.
    pub fn eval(&mut self, js: &str) -> serde_json::Value {
        let r = self.call(
            "Runtime.evaluate",
            serde_json::json!({ "expression": js, "returnByValue": true, "awaitPromise": true }),
        );
        assert!(
            r["exceptionDetails"].is_null(),
            "{js}: {}",
            r["exceptionDetails"]
        );
        r["result"]["value"].clone()
    }

    /// Waits until `js` is truthy; its value. Fails saying `what`.
    pub fn wait_for(&mut self, js: &str, limit: Duration, what: &str) -> serde_json::Value {
        let started = Instant::now();
        loop {
            let v = self.eval(js);
            if !(v.is_null() || v == false || v == "" || v == 0) {
                return v;
            }
            assert!(started.elapsed() < limit, "{what} (within {limit:?})");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Opens `url` and waits for the page to load.
    pub fn goto(&mut self, url: &str) {
        self.call("Page.navigate", serde_json::json!({ "url": url }));
        self.wait_for(
            "document.readyState === 'complete' && location.href !== 'about:blank'",
            Duration::from_secs(20),
            "the page did not load",
        );
    }

    /// Clicks the element `selector` matches, as a person would (the click
    /// event it gets is the same).
    pub fn click(&mut self, selector: &str) {
        let js = format!(
            "(() => {{ const e = document.querySelector({s}); if (!e) throw new Error('no ' + {s}); \
             if (e.disabled) throw new Error({s} + ' is disabled'); e.click(); return true; }})()",
            s = serde_json::json!(selector)
        );
        self.eval(&js);
    }

    /// Types `text` into the field `selector` matches (replacing its value).
    pub fn fill(&mut self, selector: &str, text: &str) {
        let js = format!(
            "(() => {{ const e = document.querySelector({s}); if (!e) throw new Error('no ' + {s}); \
             e.focus(); e.value = {t}; e.dispatchEvent(new Event('input', {{bubbles: true}})); \
             e.dispatchEvent(new Event('change', {{bubbles: true}})); return true; }})()",
            s = serde_json::json!(selector),
            t = serde_json::json!(text)
        );
        self.eval(&js);
    }

    /// The text of the element `selector` matches.
    pub fn text(&mut self, selector: &str) -> String {
        let js = format!(
            "(document.querySelector({s}) || {{}}).textContent || ''",
            s = serde_json::json!(selector)
        );
        self.eval(&js).as_str().unwrap_or("").to_string()
    }

    /// Saves a PNG of the whole page to `path`.
    pub fn screenshot(&mut self, path: &Path) {
        let r = self.call(
            "Page.captureScreenshot",
            serde_json::json!({ "format": "png", "captureBeyondViewport": true }),
        );
        let png = base64::engine::general_purpose::STANDARD
            .decode(r["data"].as_str().unwrap())
            .expect("the screenshot is base64");
        assert!(png.starts_with(b"\x89PNG"), "not a PNG");
        std::fs::write(path, png).unwrap();
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}

/// A GET whose body is bytes (a download): (status, body).
pub fn http_bytes(addr: &str, path: &str) -> (u16, Vec<u8>) {
    tonus_benches::station::http_bytes(addr, "GET", path, None, "")
        .unwrap_or_else(|e| panic!("{e:#}"))
}

/// A request to the station, as `tonus bench station` makes it: (status, body).
pub fn http(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
) -> (u16, String) {
    tonus_benches::station::http(addr, method, path, token, body)
        .unwrap_or_else(|e| panic!("{e:#}"))
}
