"""A static HTTP server on 127.0.0.1 for the viewer and the browser tests: URL prefixes mapped to
folders, the MIME types a module page needs, no directory listings, nothing outside the folders."""

from __future__ import annotations

import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

MIME = {
    ".js": "text/javascript",
    ".mjs": "text/javascript",
    ".json": "application/json",
    ".html": "text/html; charset=utf-8",
    ".css": "text/css",
    ".wgsl": "text/plain; charset=utf-8",
    ".glsl": "text/plain; charset=utf-8",
    ".hlsl": "text/plain; charset=utf-8",
    ".exr": "application/octet-stream",
    ".glb": "model/gltf-binary",
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".wasm": "application/wasm",
}


class _Handler(SimpleHTTPRequestHandler):
    def __init__(self, *args, routes: dict[str, Path], **kwargs):
        self.routes = routes
        super().__init__(*args, directory=str(next(iter(routes.values()))), **kwargs)

    def translate_path(self, path: str) -> str:
        path = unquote(urlsplit(path).path)
        for prefix in sorted(self.routes, key=len, reverse=True):
            if path == prefix.rstrip("/") or path.startswith(prefix):
                root = self.routes[prefix].resolve()
                rel = path[len(prefix) :].lstrip("/")
                target = (root / rel).resolve()
                if target != root and root not in target.parents:
                    return str(root / "__outside__")
                if target.is_dir():
                    index = target / "index.html"
                    return str(index if index.exists() else root / "__no_listing__")
                return str(target)
        return str(Path("/nonexistent/__no_route__"))

    def guess_type(self, path) -> str:
        return MIME.get(Path(str(path)).suffix.lower(), "application/octet-stream")

    def end_headers(self) -> None:
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def log_message(self, format, *args) -> None:  # quiet: the viewer prints its own address
        pass


class StaticServer:
    """``with StaticServer({"/": folder, "/three/": three}) as s: s.url`` — serves until closed.

    port 0 picks a free port. Binds 127.0.0.1 only.
    """

    def __init__(self, routes: dict[str, Path | str], port: int = 0):
        self.routes = {k if k.endswith("/") else k + "/": Path(v) for k, v in routes.items()}
        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), partial(_Handler, routes=self.routes))
        self.httpd.daemon_threads = True
        self.thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/"

    def start(self) -> StaticServer:
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        return self

    def serve_forever(self) -> None:
        self.httpd.serve_forever()

    def close(self) -> None:
        self.httpd.shutdown() if self.thread else None
        self.httpd.server_close()

    def __enter__(self) -> StaticServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
