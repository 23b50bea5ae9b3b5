"""Run by tests/test_export_lerobot.py with an interpreter that has lerobot 0.4.x: load a
LeRobot export offline, read items with a frame history and an action horizon, and save
their images for the test to check. Prints a JSON report.

    python _lerobot_loader.py DATASET_ROOT INDEX[,INDEX...] FRAMES.npy
"""

import json
import sys

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

CAMERA = "observation.images.camera0"


def main():
    root, indices, frames_out = sys.argv[1], [int(i) for i in sys.argv[2].split(",")], sys.argv[3]
    ds = LeRobotDataset(
        "local/maniwav",
        root=root,
        video_backend="pyav",
        delta_timestamps={CAMERA: [-2 / 60, -1 / 60, 0.0], "action": [i / 60 for i in range(16)]},
    )
    report = {"len": len(ds), "fps": ds.fps, "episodes": ds.num_episodes, "items": []}
    images = []
    for i in indices:
        item = ds[i]
        images.append((item[CAMERA].permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8))
        report["items"].append(
            {
                "episode_index": int(item["episode_index"]),
                "frame_index": int(item["frame_index"]),
                "task": item["task"],
                "action": item["action"].numpy().tolist(),
                "action_is_pad": item["action_is_pad"].numpy().tolist(),
                "state": item["observation.state"].numpy().tolist(),
            }
        )
    np.save(frames_out, np.stack(images))
    print(json.dumps(report))


if __name__ == "__main__":
    main()
