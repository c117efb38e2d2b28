"""`AnalyticsQueue`: session reports on disk first, uploaded later, each stored exactly once.

A report is written to `<dir>/pending/<session_id>.json` (atomically: whole or not at all) before
any upload is tried, so a crash, a kill or a dead network loses nothing. `flush` uploads what is
pending in batches and deletes a file only once the service has answered for it: stored now, or
already stored (the service keys reports on `session_id` and lists duplicates instead of storing
twice). A crash between the upload and the delete therefore re-sends the same session id, and
the service stores it once.

What the service refuses for the report itself moves to `<dir>/rejected/` with the answer beside
it, so one bad report cannot block the queue and is still there to look at: invalid (422, 400), a
different report under its id (409), or too large even alone (413; a batch refused as too large is
split in halves first). Transport errors, 5xx, 429, a refused key (401, 403) and any other answer
(a 404 of a wrong URL says nothing about the report) leave the batch pending for the next flush.

Both folders are bounded, so an install that never reaches the service (or a service that refuses
everything) does not fill the phone: at most `max_pending` reports wait (`MAX_PENDING`; past it the
oldest, by file time, are dropped and logged) and the last `max_rejected` refused ones are kept
(`MAX_REJECTED`, each with its answer).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from client.state_dir import ID_RE, atomic_write_bytes, atomic_write_json, read_json

BATCH = 100
RETRYABLE = {429, 500, 502, 503, 504}
REFUSED = {400, 409, 413, 422}  # answers about the report: the same report will be refused again
# a few kB each: 1,000 is months of daily sessions offline and a few MB of storage
MAX_PENDING = 1000
MAX_REJECTED = 50  # enough to diagnose what the service refuses; they are never sent again

log = logging.getLogger(__name__)


def _oldest_first(paths: list[Path]) -> list[Path]:
    def mtime(p: Path) -> int:
        try:
            return p.stat().st_mtime_ns
        except OSError:  # gone meanwhile (another flush): first to go, harmlessly
            return 0

    return sorted(paths, key=lambda p: (mtime(p), p.name))


@dataclass
class FlushResult:
    uploaded: list[str] = field(default_factory=list)  # stored by this flush
    duplicates: list[str] = field(default_factory=list)  # the service had them already
    rejected: list[str] = field(default_factory=list)  # refused (moved to rejected/)
    pending: int = 0  # still queued after the flush
    error: str | None = None  # why the flush stopped early

    @property
    def delivered(self) -> list[str]:
        return self.uploaded + self.duplicates


class AnalyticsQueue:
    def __init__(self, directory: str | Path, base_url: str | None, api_key: str, *, timeout_s: float = 10.0,
                 batch: int = BATCH, http: httpx.Client | None = None, max_pending: int = MAX_PENDING,
                 max_rejected: int = MAX_REJECTED) -> None:
        self.dir = Path(directory)
        self.pending_dir = self.dir / "pending"
        self.rejected_dir = self.dir / "rejected"
        self.base_url = base_url.rstrip("/") if base_url else None
        self.api_key = api_key
        self.timeout_s = timeout_s
        self.batch = max(1, batch)
        self.http = http  # a caller's client (its transport, its event hooks); else one per flush
        self.max_pending = max(1, max_pending)
        self.max_rejected = max(0, max_rejected)

    def enqueue(self, report: dict) -> Path:
        """Persist one report; returns its file. The same session id twice keeps the first."""
        sid = str(report.get("session_id", ""))
        if not ID_RE.match(sid):
            raise ValueError(f"session_id {sid!r} is not a valid id")
        path = self.pending_dir / f"{sid}.json"
        if not path.exists():
            atomic_write_json(path, report)
            self._cap_pending()
        return path

    def _cap_pending(self) -> None:
        files = self.pending()
        if len(files) <= self.max_pending:
            return
        drop = _oldest_first(files)[: len(files) - self.max_pending]
        for p in drop:
            p.unlink(missing_ok=True)
        log.warning("analytics queue: over %d pending reports, dropped the %d oldest (%s)",
                    self.max_pending, len(drop), ", ".join(p.stem for p in drop[:5]))

    def pending(self) -> list[Path]:
        if not self.pending_dir.is_dir():
            return []
        return sorted(p for p in self.pending_dir.glob("*.json") if not p.name.startswith("."))

    def _reject(self, path: Path, why: str) -> None:
        self.rejected_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.rejected_dir / f"{path.stem}.error.txt", why.encode())
        path.replace(self.rejected_dir / path.name)
        kept = _oldest_first(list(self.rejected_dir.glob("*.json")))
        for old in kept[: max(0, len(kept) - self.max_rejected)]:
            old.unlink(missing_ok=True)
            (self.rejected_dir / f"{old.stem}.error.txt").unlink(missing_ok=True)

    def flush(self) -> FlushResult:
        out = FlushResult()
        files = self.pending()
        if self.base_url is None:
            out.pending, out.error = len(files), "no server configured"
            return out
        http = self.http or httpx.Client(base_url=self.base_url, timeout=self.timeout_s)
        try:
            i = 0
            while i < len(files):
                chunk = files[i : i + self.batch]
                reports = []
                for p in chunk:
                    doc = read_json(p)
                    if isinstance(doc, dict):
                        reports.append((p, doc))
                    else:  # an unreadable file cannot have been written by enqueue (atomic)
                        self._reject(p, "unreadable JSON")
                        out.rejected.append(p.stem)
                if not reports:
                    i += len(chunk)
                    continue
                err = self._upload(http, reports, out)
                if err == "too large" and len(chunk) > 1:
                    self.batch = max(1, len(chunk) // 2)
                    continue
                if err:
                    out.error = err
                    break
                i += len(chunk)
        finally:
            if self.http is None:
                http.close()
        out.pending = len(self.pending())
        return out

    def _upload(self, http: httpx.Client, reports: list[tuple[Path, dict]], out: FlushResult) -> str | None:
        url = f"{self.base_url}/v1/analytics/sessions"
        try:
            r = http.post(url, json={"sessions": [d for _, d in reports]}, headers={"X-Api-Key": self.api_key})
        except httpx.TransportError as exc:
            return f"{type(exc).__name__}: {exc}"
        if r.status_code == 200:
            dups = set(r.json().get("duplicates", []))
            for p, d in reports:
                sid = str(d.get("session_id"))
                (out.duplicates if sid in dups else out.uploaded).append(sid)
                p.unlink(missing_ok=True)  # answered for: stored now or before
            return None
        if r.status_code == 413 and len(reports) > 1:
            return "too large"  # the caller halves the batch
        if r.status_code not in REFUSED:
            # a server in trouble, a key it does not take (yet), a wrong URL: keep everything for later
            return f"HTTP {r.status_code}: {r.text[:200]}"
        if len(reports) > 1:  # one bad report refuses the batch: find it, send the others
            for one in reports:
                if err := self._upload(http, [one], out):
                    return err
            return None
        p, d = reports[0]
        self._reject(p, f"HTTP {r.status_code}: {r.text[:2000]}")
        out.rejected.append(str(d.get("session_id")))
        return None
