"""One game session with the fidelity client library, as a game would run it.

    python game_session.py SERVER_URL API_KEY STATE_DIR [GPU] [DEVICE_MODEL]

At start: ask for this GPU's settings (never longer than the deadline; offline, the last known or
the bundled ones). During play: hand every presented frame's interval to the recorder, and a
thermal reading now and then. At the end: the report goes to the on-disk queue first, then the
queue is flushed (a report that cannot be sent now is sent at a later start).

The frame loop here stands in for the game's: it "presents" frames at the served target.
"""

import sys

from client import AnalyticsQueue, SessionRecorder, SettingsClient


def main(argv: list[str]) -> int:
    server, api_key, state_dir = argv[:3]
    gpu = argv[3] if len(argv) > 3 else "Adreno (TM) 530"  # glGetString(GL_RENDERER)
    model = argv[4] if len(argv) > 4 else "Samsung Galaxy S7"  # Build.MODEL

    settings_client = SettingsClient(base_url=server, state_dir=state_dir, gpu=gpu, device_model=model,
                                     app_version="1.4.2", deadline_s=3.0)
    settings = settings_client.fetch()  # never raises: offline, the last known or bundled settings
    if not settings.supported:
        print(f"this GPU cannot run the game: {settings.reason}")
        return 1
    print(f"settings: {settings.tier} at {settings.target_fps} FPS ({settings.source}), "
          f"{len(settings.knobs)} knobs")

    recorder = SessionRecorder.start(settings_client, settings)
    frame_ms = 1000.0 / settings.target_fps
    for frame in range(settings.target_fps * 60):  # one minute of play
        recorder.frame(frame_ms * (1.3 if frame % 100 == 0 else 1.0))  # now and then a slow frame
        if frame % (settings.target_fps * 10) == 0:
            recorder.thermal(headroom=0.4, status=0)  # PowerManager.getThermalHeadroom(), if any
    report = recorder.finish()

    queue = AnalyticsQueue(f"{state_dir}/queue", base_url=server, api_key=api_key)
    queue.enqueue(report)  # on disk before any upload: a crash or no network loses nothing
    result = queue.flush()
    print(f"report {report['session_id']}: delivered {result.delivered}, pending {result.pending}"
          + (f" ({result.error})" if result.error else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
