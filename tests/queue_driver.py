"""A separate process that uses the analytics queue, for the crash tests: the test kills it with
SIGKILL at the point it announces on stdout.

    python -m tests.queue_driver write-then-hang DIR URL KEY REPORT_JSON
    python -m tests.queue_driver upload-then-hang DIR URL KEY REPORT_JSON
    python -m tests.queue_driver flush DIR URL KEY
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import httpx

from client.analytics_queue import AnalyticsQueue


def main(argv: list[str]) -> int:
    mode, directory, url, key = argv[:4]
    if mode == "write-then-hang":
        q = AnalyticsQueue(Path(directory), url, key)
        q.enqueue(json.loads(argv[4]))
        print("written", flush=True)
        time.sleep(120)  # killed here: written, never uploaded
        q.flush()
        return 0
    if mode == "upload-then-hang":
        def hang(r: httpx.Response) -> None:
            if r.request.method == "POST" and r.status_code == 200:
                r.read()
                print("posted", flush=True)
                time.sleep(120)  # killed here: the service stored it, the file is still pending

        http = httpx.Client(timeout=10, event_hooks={"response": [hang]})
        q = AnalyticsQueue(Path(directory), url, key, http=http)
        q.enqueue(json.loads(argv[4]))
        q.flush()
        return 0
    if mode == "flush":
        r = AnalyticsQueue(Path(directory), url, key).flush()
        print(json.dumps({"uploaded": r.uploaded, "duplicates": r.duplicates, "pending": r.pending,
                          "error": r.error}), flush=True)
        return 0
    raise SystemExit(f"unknown mode {mode}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
