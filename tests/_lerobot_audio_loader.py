"""Run by tests/test_lerobot_audio.py with an interpreter that has lerobot 0.4.x and the
adapter: load a LeRobot export with the per-frame audio blocks through ``LeRobotDataset``
(``delta_timestamps`` over ``observation.audio.mic_0``: ManiWAV's 120 blocks) and through
``LeRobotAudioWindows`` (raw and ast), and save what they give for the test to compare.

    python _lerobot_audio_loader.py DATASET_ROOT INDEX[,INDEX...] OUT_DIR
"""

import json
import sys

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from maniwav_data.torch.lerobot_audio import LeRobotAudioWindows

KEY = "observation.audio.mic_0"


def main():
    root, indices, out = sys.argv[1], [int(i) for i in sys.argv[2].split(",")], sys.argv[3]
    ds = LeRobotDataset(
        "local/maniwav",
        root=root,
        video_backend="pyav",
        delta_timestamps={KEY: [(j - 119) / 60 for j in range(120)]},
    )
    raw = LeRobotAudioWindows(ds, audio_features="raw", audio_end_after_frame_s=1 / 60)
    feats = LeRobotAudioWindows(ds, audio_features="ast", audio_end_after_frame_s=1 / 60)
    report = {"items": []}
    for i in indices:
        item = raw[i]
        np.save(f"{out}/blocks{i}.npy", item[KEY].numpy())
        np.save(f"{out}/pad{i}.npy", item[f"{KEY}_is_pad"].numpy())
        np.save(f"{out}/window{i}.npy", item["observation.audio.contact"].numpy())
        np.save(f"{out}/ast{i}.npy", feats[i]["observation.audio.contact"].numpy())
        report["items"].append(
            {
                "index": int(item["index"]),
                "window_is_pad": bool(item["observation.audio.contact_is_pad"]),
                "blocks_shape": list(item[KEY].shape),
                "dtype": str(item[KEY].dtype),
            }
        )
    print(json.dumps(report))


if __name__ == "__main__":
    main()
