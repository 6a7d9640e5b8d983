"""A screenshot of a page after it has had time to load, through Chromium's DevTools protocol.

    python3 scripts/screenshot.py URL OUT.png [WAIT_S] [WIDTH] [HEIGHT]

`chromium --headless --screenshot` shoots at the load event, before the Rerun web viewer
has fetched and laid out a recording; this waits WAIT_S seconds (default 20) of real time
first. Needs `chromium` and the `websocket-client` package.
"""
import base64
import json
import subprocess
import sys
import tempfile
import time
import urllib.request

import websocket


def main(url: str, out: str, wait_s: float = 20.0, width: int = 1800, height: int = 1000) -> None:
    port = 9333
    profile = tempfile.mkdtemp()
    chrome = subprocess.Popen(
        ["chromium", "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         f"--remote-debugging-port={port}", f"--user-data-dir={profile}", f"--window-size={width},{height}",
         "--hide-scrollbars", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            try:
                pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json"))
                break
            except OSError:
                time.sleep(0.2)
        else:
            sys.exit("screenshot: chromium's DevTools did not answer")
        page = next(p for p in pages if p.get("type") == "page")
        ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=60)
        ids = iter(range(1, 1_000_000))

        def call(method: str, **params):
            i = next(ids)
            ws.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                msg = json.loads(ws.recv())
                if msg.get("id") == i:
                    if "error" in msg:
                        sys.exit(f"screenshot: {method}: {msg['error']}")
                    return msg.get("result", {})

        call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        call("Page.navigate", url=url)
        time.sleep(wait_s)
        png = call("Page.captureScreenshot", format="png")["data"]
        with open(out, "wb") as f:
            f.write(base64.b64decode(png))
        ws.close()
    finally:
        chrome.terminate()
        chrome.wait()


if __name__ == "__main__":
    a = sys.argv[1:]
    main(a[0], a[1], *(float(a[2]),) if len(a) > 2 else (), *(int(x) for x in a[3:5]))
