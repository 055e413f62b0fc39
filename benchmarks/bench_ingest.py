"""Ingest speed: a 10-minute, 3-camera, 5 Hz recording against a raw scan and scan + decode.

Writes the recording with RecordingWriter into a temporary folder (640x480 JPEGs, GPS 10 Hz,
IMU 50 Hz, odometry 50 Hz, cmd_vel 5 Hz, about 1 m/s along a random-walk-ish trajectory),
then times, in the same run:

* (a) a raw scan: every message read, none deserialised;
* (b) the same scan plus deserialising and decoding only the node images (on 2 threads);
* the full ingest into a temporary SQLite store, as it runs by default (node JPEGs validated
  by a 1/8-scale decode, see ``topomap.ingest.images.validate_jpeg``) and with
  ``is_full_decode`` (every node JPEG decoded in full, as in (b)).

Target: ingest <= 1.5x (b).

    .venv/bin/python benchmarks/bench_ingest.py [--minutes 10] [--format ros2-mcap]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.ingest.images import decode_compressed_image, parse_compressed_format
from topomap.ingest.pipeline import IngestOptions, ingest_recording
from topomap.ingest.recording import Recording, RecordingFormat
from topomap.ingest.writer import RecordingWriter
from topomap.robot_config import RobotConfig, load_robot_config
from topomap.store import Store

REPO = Path(__file__).resolve().parents[1]
ROBOT = REPO / "data" / "robots" / "husky-oakd.yaml"
ORIGIN = GeoOrigin(45.5017, -73.5673, 30.0)
START_NS = 1_700_000_000_000_000_000
WIDTH, HEIGHT = 640, 480
DISTINCT_FRAMES = 24


def make_jpegs(rng: np.random.Generator) -> list[bytes]:
    """Distinct textured 640x480 JPEGs (quality 90), so decode cost and sizes are realistic."""
    out = []
    for _ in range(DISTINCT_FRAMES):
        noise = rng.integers(0, 256, (HEIGHT // 8, WIDTH // 8, 3), dtype=np.uint8)
        image = cv2.resize(noise, (WIDTH, HEIGHT), interpolation=cv2.INTER_CUBIC)
        image = cv2.GaussianBlur(image, (5, 5), 1.5)
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(data.tobytes())
    return out


def write_recording(path: Path, fmt: RecordingFormat, robot: RobotConfig, minutes: float) -> int:
    rng = np.random.default_rng(0)
    jpegs = make_jpegs(rng)
    frame = LocalFrame(ORIGIN)
    duration_s = minutes * 60.0
    events: list[tuple[int, str, int]] = []
    for kind, hz in (("gps", 10.0), ("imu", 50.0), ("odom", 50.0), ("cam", 5.0)):
        events += [(START_NS + round(i * 1e9 / hz), kind, i) for i in range(int(duration_s * hz))]
    events.sort()
    # ~1 m/s with a slowly wandering yaw rate.
    dt = 0.02
    steps = int(duration_s / dt) + 2
    omega = np.convolve(rng.normal(0.0, 0.6, steps), np.ones(100) / 100, mode="same")
    yaw = np.cumsum(omega) * dt
    v = 1.0
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1) * v * dt, axis=0)
    count = 0
    with RecordingWriter(path, fmt) as writer:
        for spec in robot.cameras:
            if spec.info_topic:
                writer.write_camera_info(
                    spec.info_topic, START_NS, spec.model().scaled(WIDTH, HEIGHT)
                )
        for stamp, kind, i in events:
            k = min(int((stamp - START_NS) / 1e9 / dt), steps - 1)
            position = np.array([xy[k, 0], xy[k, 1], 0.0])
            if kind == "gps":
                lat, lon, alt = frame.to_wgs84((position + robot.gps_antenna_m)[None])
                writer.write_gps_fix(
                    "/gps/fix",
                    stamp,
                    lat_deg=float(lat[0]),
                    lon_deg=float(lon[0]),
                    alt_m=float(alt[0]),
                )
            elif kind == "imu":
                writer.write_imu(
                    "/imu/data",
                    stamp,
                    quaternion_from_yaw(yaw[k]),
                    angular_velocity_radps=(0.0, 0.0, omega[k]),
                )
            elif kind == "odom":
                writer.write_odometry(
                    "/odometry/filtered",
                    stamp,
                    position,
                    quaternion_from_yaw(yaw[k]),
                    v_mps=v,
                    omega_radps=omega[k],
                )
            else:
                writer.write_twist("/cmd_vel", stamp, v, float(omega[k]))
                for c, spec in enumerate(robot.cameras):
                    writer.write_compressed_image(
                        spec.topic,
                        stamp,
                        jpegs[(i + 7 * c) % DISTINCT_FRAMES],
                        "rgb8; jpeg compressed bgr8",
                    )
                count += 3
    return count


def raw_scan(path: Path) -> int:
    total = 0
    with Recording.open(path) as recording:
        for raw in recording.iter_raw(list(recording.topics)):
            total += len(raw.data)
    return total


def scan_and_decode(path: Path, wanted: dict[str, set[int]]) -> int:
    """Raw scan; deserialise and decode only the images whose header stamp is in ``wanted``."""
    decoded = 0
    with Recording.open(path) as recording, ThreadPoolExecutor(max_workers=2) as pool:
        futures = []
        for raw in recording.iter_raw(list(recording.topics)):
            stamps = wanted.get(raw.topic)
            if stamps is None or recording.header_stamp_ns(raw) not in stamps:
                continue
            message = recording.deserialize(raw)
            fmt = parse_compressed_format(message.format)  # type: ignore[attr-defined]
            futures.append(
                pool.submit(decode_compressed_image, fmt, message.data.tobytes())  # type: ignore[attr-defined]
            )
        for future in futures:
            future.result()
            decoded += 1
    return decoded


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--format", default="ros1", choices=[f.value for f in RecordingFormat])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    fmt = RecordingFormat(args.format)
    robot = load_robot_config(ROBOT)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        path = root / ("run.bag" if fmt is RecordingFormat.ROS1 else "run")
        started = time.perf_counter()
        images = write_recording(path, fmt, robot, args.minutes)
        size = sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir()))
        print(
            f"wrote {args.minutes:g} min {fmt.value} recording: {images} images, "
            f"{size / 2**20:.0f} MiB in {time.perf_counter() - started:.1f} s"
        )
        raw_scan(path)  # warm the page cache

        def run_ingest(is_full_decode: bool = False) -> dict[str, object]:
            db = root / f"store-{time.monotonic_ns()}.sqlite"
            options = IngestOptions(is_full_decode=is_full_decode)
            with Store.open(db) as store:
                result = ingest_recording(
                    store, path, robot, site="bench", map_name="bench", options=options
                )
            return result.summary

        summary = run_ingest()  # first run: also gives the node images that (b) decodes
        with Store.open(next(root.glob("store-*.sqlite"))) as store:
            info = store.get_map("bench")
            built = store.load_built(info.id)
            assert built is not None
            wanted: dict[str, set[int]] = {}
            topics = {spec.name: spec.topic for spec in robot.cameras}
            for node in range(int(built.topo.visited_mask.sum())):
                for record in store.node_images(info.id, node):
                    wanted.setdefault(topics[record.camera], set()).add(record.stamp_ns)
        # Rounds interleave the three, so load from other processes hits them alike. CPU
        # seconds (all threads) are printed too: on a shared machine they vary less than wall.
        runs = {
            "scan": lambda: raw_scan(path),
            "decode": lambda: scan_and_decode(path, wanted),
            "ingest": run_ingest,
            "ingest_full": lambda: run_ingest(is_full_decode=True),
        }
        wall: dict[str, list[float]] = {name: [] for name in runs}
        cpu: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(args.repeats):
            for name, run in runs.items():
                started, started_cpu = time.perf_counter(), time.process_time()
                run()
                wall[name].append(time.perf_counter() - started)
                cpu[name].append(time.process_time() - started_cpu)
        n_decoded = scan_and_decode(path, wanted)
    print(
        f"nodes {summary['nodes']}, node images {summary['images']} (decoded in (b): {n_decoded}),"
        f" samples {summary['samples']}, distance {summary['distance_m']} m"
    )
    print(f"{'step':<34}{'wall s':>8}{'x (a)':>7}{'x (b)':>7}{'cpu s':>8}{'x (a)':>7}{'x (b)':>7}")
    labels = {
        "scan": "(a) raw scan",
        "decode": "(b) scan + decode node images",
        "ingest": "ingest (full pipeline, SQLite)",
        "ingest_full": "ingest, JPEGs fully decoded",
    }
    for name, label in labels.items():
        w, c = min(wall[name]), min(cpu[name])
        w_a, w_b, c_a, c_b = (
            min(wall["scan"]),
            min(wall["decode"]),
            min(cpu["scan"]),
            min(cpu["decode"]),
        )
        ratios = f"{w / w_a:>7.2f}{w / w_b:>7.2f}{c:>8.2f}{c / c_a:>7.2f}{c / c_b:>7.2f}"
        print(f"{label:<34}{w:>8.2f}{ratios}")
    ratio = min(wall["ingest"]) / min(wall["decode"])
    verdict = "meets" if ratio <= 1.5 else "misses"
    print(
        f"ingest / (b), wall: {ratio:.2f} ({verdict} the <= 1.5 target); "
        f"cpu: {min(cpu['ingest']) / min(cpu['decode']):.2f}; with full JPEG decodes, wall "
        f"{min(wall['ingest_full']) / min(wall['decode']):.2f}, "
        f"cpu {min(cpu['ingest_full']) / min(cpu['decode']):.2f}"
    )


if __name__ == "__main__":
    main()
