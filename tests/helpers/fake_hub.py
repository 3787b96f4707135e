"""A loopback stand-in for the Hugging Face Hub endpoints that uploads use, for tests without network access.

`FakeHub` serves, on 127.0.0.1 only, what `huggingface_hub` calls to create a repository and commit files to it:

- `POST /api/repos/create`;
- `POST /api/validate-yaml` (the README front matter must parse as a YAML mapping);
- `POST /api/{type}s/{namespace}/{name}/preupload/{revision}`, answering "regular" for every file, so that the file
  contents come inline (base64) in the commit payload instead of through LFS or Xet storage;
- `POST /api/{type}s/{namespace}/{name}/commit/{revision}` (NDJSON);
- `POST` and `DELETE /api/{type}s/{namespace}/{name}/tag/{...}`.

`GET /api/agent-harnesses`, which `huggingface_hub` fetches on its own (best effort, for its user agent), gets a 404
without being counted as unknown. Write requests without an `Authorization: Bearer ...` header get a 401, as on the Hub. Anything else gets a 404
and is recorded in `unknown_requests`, so a test sees when the client starts using a new endpoint. Requests over
`MAX_BODY_BYTES` get a 413. The files of every repository, the commits and every README sent for validation are
kept in memory. `populate_cache` writes a repository into a Hugging Face cache directory, where
`hf_hub_download(..., local_files_only=True)` and `HF_HUB_OFFLINE=1` find it.
"""

import base64
import hashlib
import json
import re
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Self

import yaml

MAX_BODY_BYTES = 64 * 1024 * 1024
_BEST_EFFORT_GETS = ("/api/agent-harnesses",)
_REPO_ROUTE = re.compile(r"^/api/(models|datasets|spaces)/([^/]+/[^/]+)/(preupload|commit|tag)/(.+)$")


@dataclass
class FakeRepo:
    repo_type: str
    repo_id: str
    private: bool | None
    files: dict[str, bytes] = field(default_factory=dict)
    commits: list[dict] = field(default_factory=list)
    tags: dict[str, str] = field(default_factory=dict)

    @property
    def head(self) -> str:
        return self.commits[-1]["oid"] if self.commits else "0" * 40


class FakeHub:
    """The loopback server; use as a context manager (`with FakeHub() as hub: ... hub.url`)."""

    def __init__(self):
        self.repos: dict[tuple[str, str], FakeRepo] = {}
        self.validated_cards: list[str] = []
        self.unknown_requests: list[tuple[str, str]] = []
        self.unauthorized_requests: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), _make_handler(self))
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, name="fake-hub", daemon=True)

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"

    def __enter__(self) -> Self:
        self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=10)

    def repo(self, repo_id: str, repo_type: str = "model") -> FakeRepo:
        return self.repos[(repo_type, repo_id)]

    def populate_cache(self, cache_dir: str | Path, repo_id: str, repo_type: str = "model") -> Path:
        """Write the repository's files as the `main` snapshot of a Hugging Face hub cache; returns the snapshot."""
        repo = self.repo(repo_id, repo_type)
        storage = Path(cache_dir) / f"{repo_type}s--{repo_id.replace('/', '--')}"
        snapshot = storage / "snapshots" / repo.head
        for path, content in repo.files.items():
            target = snapshot / path
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(content)
        (storage / "refs").mkdir(parents=True, exist_ok=True)
        (storage / "refs" / "main").write_text(repo.head)
        return snapshot

    # Request handling, called from the server threads with the lock held.

    def handle(self, method: str, path: str, authorized: bool, body: bytes) -> tuple[int, dict, dict]:
        """(status, JSON answer, extra headers) of one request."""
        path = path.split("?", 1)[0]
        if method == "GET" and path in _BEST_EFFORT_GETS:
            return 404, {"error": "FakeHub does not serve this optional endpoint"}, {}
        if method == "POST" and path == "/api/validate-yaml":
            return self._validate_yaml(json.loads(body))
        if not authorized:
            self.unauthorized_requests.append((method, path))
            return 401, {"error": "Invalid username or password."}, {}
        if method == "POST" and path == "/api/repos/create":
            return self._create_repo(json.loads(body))
        match = _REPO_ROUTE.match(path)
        if match is None:
            self.unknown_requests.append((method, path))
            return 404, {"error": f"FakeHub does not serve {method} {path}"}, {}
        type_plural, repo_id, action, rest = match.groups()
        repo = self.repos.get((type_plural[:-1], repo_id))
        if repo is None:
            return 404, {"error": "Repository not found"}, {"X-Error-Code": "RepoNotFound"}
        if method == "POST" and action == "preupload":
            files = json.loads(body)["files"]
            return (
                200,
                {"files": [{"path": f["path"], "uploadMode": "regular", "shouldIgnore": False} for f in files]},
                {},
            )
        if method == "POST" and action == "commit":
            return self._commit(repo, type_plural, body)
        if method == "POST" and action == "tag":
            repo.tags[json.loads(body)["tag"]] = repo.head
            return 200, {}, {}
        if method == "DELETE" and action == "tag":
            if repo.tags.pop(rest, None) is None:
                return 404, {"error": f"Invalid rev id: {rest}"}, {"X-Error-Code": "RevisionNotFound"}
            return 200, {}, {}
        self.unknown_requests.append((method, path))
        return 404, {"error": f"FakeHub does not serve {method} {path}"}, {}

    def _validate_yaml(self, payload: dict) -> tuple[int, dict, dict]:
        content = payload["content"]
        self.validated_cards.append(content)
        parts = content.split("---", 2)
        try:
            metadata = yaml.safe_load(parts[1]) if content.startswith("---") and len(parts) == 3 else None
        except yaml.YAMLError as error:
            return 400, {"errors": [{"message": f"YAML does not parse: {error}"}]}, {}
        if not isinstance(metadata, dict):
            return 400, {"errors": [{"message": "README.md has no YAML metadata block"}]}, {}
        return 200, {"errors": [], "warnings": []}, {}

    def _create_repo(self, payload: dict) -> tuple[int, dict, dict]:
        repo_type = payload.get("type") or "model"
        repo_id = f"{payload['organization']}/{payload['name']}" if payload.get("organization") else payload["name"]
        prefix = "" if repo_type == "model" else f"{repo_type}s/"
        answer = {"url": f"{self.url}/{prefix}{repo_id}", "name": repo_id}
        if (repo_type, repo_id) in self.repos:
            return 409, {**answer, "error": "You already created this repo"}, {}
        self.repos[(repo_type, repo_id)] = FakeRepo(repo_type, repo_id, payload.get("visibility") == "private")
        return 200, answer, {}

    def _commit(self, repo: FakeRepo, type_plural: str, body: bytes) -> tuple[int, dict, dict]:
        lines = [json.loads(line) for line in body.splitlines() if line.strip()]
        header = next(line["value"] for line in lines if line["key"] == "header")
        added: dict[str, bytes] = {}
        deleted: list[str] = []
        for line in lines:
            if line["key"] == "file":
                added[line["value"]["path"]] = base64.b64decode(line["value"]["content"])
            elif line["key"] == "deletedFile":
                deleted.append(line["value"]["path"])
            elif line["key"] != "header":
                return 400, {"error": f"FakeHub does not accept commit entries of kind {line['key']!r}"}, {}
        for path in deleted:
            repo.files.pop(path, None)
        repo.files.update(added)
        oid = hashlib.sha1(repo.head.encode() + body).hexdigest()
        repo.commits.append({"oid": oid, "message": header["summary"], "files": sorted(added), "deleted": deleted})
        prefix = "" if type_plural == "models" else f"{type_plural}/"
        return 200, {"commitUrl": f"{self.url}/{prefix}{repo.repo_id}/commit/{oid}", "commitOid": oid}, {}


def _make_handler(hub: FakeHub) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        timeout = 30  # seconds per socket operation: a stuck client cannot hold a server thread forever

        def _answer(self) -> None:
            length = int(self.headers.get("Content-Length") or 0)
            if length > MAX_BODY_BYTES:
                self._send(413, {"error": f"FakeHub accepts bodies up to {MAX_BODY_BYTES} bytes"}, {})
                self.close_connection = True
                return
            body = self.rfile.read(length) if length else b""
            authorized = self.headers.get("Authorization", "").startswith("Bearer ")
            with hub.lock:
                status, answer, headers = hub.handle(self.command, self.path, authorized, body)
            self._send(status, answer, headers)

        def _send(self, status: int, answer: dict, headers: dict) -> None:
            data = json.dumps(answer).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            for key, value in headers.items():
                self.send_header(key, value)
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(data)

        do_GET = do_HEAD = do_POST = do_PUT = do_DELETE = _answer

        def log_message(self, format, *args) -> None:
            pass

    return Handler
