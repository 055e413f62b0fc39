from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from topomap.cli import main
from topomap.errors import ImportFolderError
from topomap.geometry.frames import rotation_from_rpy
from topomap.ingest.reference_folder import read_reference_folder
from topomap.model import EdgeKind, NodeKind, Traversability, Visibility
from topomap.robot_config import load_robot_config
from topomap.store.store import Store

ROBOT = Path(__file__).resolve().parents[3] / "data" / "robots" / "husky-oakd.yaml"


def write_reference_folder(folder: Path) -> None:
    """A map in the release's layout: 4 visited nodes heading east, 1 frontier, 6 edges."""
    (folder / "nodes").mkdir(parents=True)
    (folder / "edges").mkdir()
    (folder / "map.json").write_text(
        json.dumps({"resolution": 3.0, "grid_resolution": 2.0, "current_node": 3})
    )
    for i in range(4):
        node = folder / "nodes" / str(i)
        node.mkdir()
        rotation = np.eye(4)
        rotation[:3, :3] = rotation_from_rpy(0, 0, 0.0)
        data = {
            "type": "RealMapNode",
            "translation": [float(i), 0.0, 0.0],
            "t": 100.0 + i,
            "rotation": rotation.tolist(),
        }
        (node / "node.json").write_text(json.dumps(data))
        for c, name in enumerate(("left", "front", "right")):
            image = np.full((48, 64, 3), (i * 40, c * 80, 200), np.uint8)
            cv2.imwrite(str(node / f"{name}.png"), image)
    frontier = folder / "nodes" / "10"
    frontier.mkdir()
    (frontier / "node.json").write_text(
        json.dumps({"type": "MapNode", "translation": [5.0, 0.0, 0.0]})
    )
    edges = [
        (0, 1, "Traversability.DRIVEN", "Visiblity.ATOB"),
        (1, 2, "Traversability.DRIVEN", "Visiblity.ATOB"),
        (3, 2, "Traversability.DRIVEN", "Visiblity.BTOA"),  # stored B->A: becomes (2, 3) a_to_b
        (0, 2, "Traversability.TRAVERSABLE", "Visiblity.ATOB"),
        (1, 3, "Traversability.UNTRAVERSABLE", "Visiblity.ATOB"),
        (3, 10, "Traversability.UNKNOWN", "Visiblity.ATOB"),
        (2, 0, "Traversability.TRAVERSABLE", "Visiblity.BTOA"),  # duplicate of (0, 2)
    ]
    for k, (a, b, trav, vis) in enumerate(edges):
        (folder / "edges" / f"{k}.json").write_text(
            json.dumps({"traversability": trav, "nodeA": a, "nodeB": b, "visibility": vis})
        )


def test_reference_folder_imports_same_nodes_edges_and_states(tmp_path: Path) -> None:
    folder = tmp_path / "ref_map"
    write_reference_folder(folder)
    db = tmp_path / "store.sqlite"
    assert main(["import", "folder", str(folder), "--db", str(db), "--robot", str(ROBOT)]) == 0
    with Store.open(db, create=False) as store:
        info = store.get_map("ref_map")
        topo = store.load_map(info.id)
        assert topo.num_nodes == 5
        assert topo.node(4).kind is NodeKind.FRONTIER
        np.testing.assert_allclose(topo.positions[:, 0], [0, 1, 2, 3, 5])
        assert topo.stamps_ns[:4].tolist() == [
            100_000_000_000 + i * 1_000_000_000 for i in range(4)
        ]
        edges = {
            (e.a, e.b): (e.kind, e.state, e.visibility)
            for e in map(topo.edge, range(topo.num_edges))
        }
        T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN
        assert edges == {
            (0, 1): (EdgeKind.DRIVEN, T, Visibility.A_TO_B),
            (1, 2): (EdgeKind.DRIVEN, T, Visibility.A_TO_B),
            (2, 3): (EdgeKind.DRIVEN, T, Visibility.A_TO_B),
            (0, 2): (EdgeKind.NEIGHBOUR, T, Visibility.A_TO_B),
            (1, 3): (EdgeKind.NEIGHBOUR, U, Visibility.A_TO_B),
            (3, 4): (EdgeKind.FRONTIER, K, Visibility.A_TO_B),
        }
        images = store.node_images(info.id, 2)
        assert [(i.camera, i.width, i.height) for i in images] == [
            ("left", 64, 48),
            ("front", 64, 48),
            ("right", 64, 48),
        ]
        decoded = cv2.imdecode(np.frombuffer(images[1].data, np.uint8), cv2.IMREAD_COLOR)
        assert decoded[0, 0].tolist() == [80, 80, 200]
        built = store.load_built(info.id)
        assert built is not None
        # Node 1 is 1 m ahead of node 0's front camera: it is seen there, near the image centre.
        rows = [
            k
            for k in range(len(built.visibility))
            if built.visibility.viewer[k] == 0 and built.visibility.target[k] == 1
        ]
        assert [int(built.visibility.camera[k]) for k in rows] == [1]
        assert abs(built.visibility.pixel[rows[0], 0] - 32) < 1.5
        assert len(store.recordings(info.id)) == 1
    # Importing the same folder again adds nothing.
    assert main(["import", "folder", str(folder), "--db", str(db), "--robot", str(ROBOT)]) == 0
    with Store.open(db, create=False) as store:
        assert len(store.recordings(store.get_map("ref_map").id)) == 1


def test_enum_strings_are_parsed_not_evaluated(tmp_path: Path) -> None:
    folder = tmp_path / "ref_map"
    write_reference_folder(folder)
    (folder / "edges" / "0.json").write_text(
        json.dumps(
            {
                "traversability": "__import__('os').system('true')",
                "nodeA": 0,
                "nodeB": 1,
                "visibility": "Visiblity.ATOB",
            }
        )
    )
    with pytest.raises(
        ImportFolderError, match=r"0.json: traversability \"__import__\('os'\).*is not one of"
    ):
        read_reference_folder(folder, load_robot_config(ROBOT))


def test_missing_image_and_bad_node_are_named(tmp_path: Path) -> None:
    folder = tmp_path / "ref_map"
    write_reference_folder(folder)
    (folder / "nodes" / "2" / "right.png").unlink()
    with pytest.raises(ImportFolderError, match=r"nodes/2: visited node lacks right.png"):
        read_reference_folder(folder, load_robot_config(ROBOT))
    (folder / "nodes" / "1" / "node.json").write_text(
        json.dumps({"type": "RealMapNode", "translation": [0, 0]})
    )
    with pytest.raises(
        ImportFolderError, match=r"nodes/1/node.json: translation must have 3 numbers"
    ):
        read_reference_folder(folder, load_robot_config(ROBOT))


def test_cli_reports_bad_folder_with_exit_2(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    assert (
        main(
            [
                "import",
                "folder",
                str(tmp_path),
                "--db",
                str(tmp_path / "s.sqlite"),
                "--robot",
                str(ROBOT),
            ]
        )
        == 2
    )
    assert "has no map.json" in caplog.text


@pytest.mark.slow
def test_import_folder_from_any_working_folder_finds_the_shipped_robot(tmp_path: Path) -> None:
    folder = tmp_path / "release" / "zone_a"
    write_reference_folder(folder)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    db = tmp_path / "s.sqlite"
    done = subprocess.run(
        [sys.executable, "-m", "topomap.cli", "import", "folder", str(folder), "--db", str(db)],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    with Store.open(db, create=False) as store:
        info = store.get_map("zone_a")
        assert info.robot.name == load_robot_config(ROBOT).name
        assert store.load_map(info.id).num_nodes == 5
