"""The farm's HTTP API, as the add-on uses it: submit, status, download (the Python standard
library only, so the add-on installs as a plain zip). Errors are `FarmError` with the farm's own
message (its JSON error body: {"error": {"code", "message"}}).
"""

import json
import urllib.error
import urllib.request
import uuid


class FarmError(Exception):
    """A request the farm refused or could not be reached for."""


class Client:
    def __init__(self, server, token=None, timeout=60.0):
        self.server = server.rstrip("/")
        self.token = token or None
        self.timeout = timeout

    def _request(self, method, path, body=None, headers=None):
        req = urllib.request.Request(self.server + path, data=body, method=method, headers=dict(headers or {}))
        if self.token:
            req.add_header("Authorization", "Bearer " + self.token)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                return r.read()
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                msg = json.loads(raw)["error"]["message"]
            except (ValueError, KeyError, TypeError):
                msg = raw.decode("utf-8", "replace")[:500]
            raise FarmError(f"{method} {path}: {e.code} {msg}") from None
        except (urllib.error.URLError, OSError) as e:
            raise FarmError(f"cannot reach the farm at {self.server}: {getattr(e, 'reason', e)}") from None

    def submit(self, scene_bytes, settings):
        """POST /v1/jobs (multipart: the scene and the settings JSON); returns the job's status."""
        boundary = "hemifarm-" + uuid.uuid4().hex
        parts = [
            f'--{boundary}\r\nContent-Disposition: form-data; name="scene"; filename="scene.glb"\r\n'
            "Content-Type: model/gltf-binary\r\n\r\n".encode(),
            scene_bytes,
            f'\r\n--{boundary}\r\nContent-Disposition: form-data; name="settings"\r\n'
            "Content-Type: application/json\r\n\r\n".encode(),
            json.dumps(settings).encode(),
            f"\r\n--{boundary}--\r\n".encode(),
        ]
        body = b"".join(parts)
        headers = {"Content-Type": f"multipart/form-data; boundary={boundary}"}
        return json.loads(self._request("POST", "/v1/jobs", body, headers))

    def job(self, job_id):
        """GET /v1/jobs/{id}: the job's status."""
        return json.loads(self._request("GET", f"/v1/jobs/{job_id}"))

    def result(self, job_id):
        """The EXR of a job of one frame."""
        return self._request("GET", f"/v1/jobs/{job_id}/result")

    def frame_result(self, job_id, frame):
        """The EXR of frame `frame` of a job of several frames."""
        return self._request("GET", f"/v1/jobs/{job_id}/frames/{frame}/result")
