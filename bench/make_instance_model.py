"""Build bench/data/instance_exemplar_model.zip: ``instance-exemplar-joint-uap`` with its registry
defaults (the full protocol: ``work_scale=1``, nine UCM levels, 20 BCFW passes for stage 1, 10
for stage 2, τ from {0, 0.5, 1, 2}, the 3×3 scale grid on the validation frames, both pruners)
except that it trains on the first ``N`` training frames of the demo dataset only (session 4:
N = 8, of which 2 are held out for validation; session 5, with Table 6.1 E4 and the Table 6.2
transition features: 155 CPU s on a loaded machine, peak RSS 1.0 GB). Usage::

    NYUD_HOME=... python bench/make_instance_model.py OUT.zip 8
"""

from __future__ import annotations

import os
import sys
import time


def main(out: str, frames: int) -> None:
    from threadpoolctl import threadpool_limits

    from nyud.baselines import artifacts
    from nyud.baselines.data import open_split
    from nyud.baselines.instance.methods import ExemplarJointUAP, JointConfig

    train = open_split(os.environ.get("NYUD_HOME", "datasets"), "synthetic", "1.0.0", "train", "default")
    with threadpool_limits(1):
        t0 = time.process_time()
        model = ExemplarJointUAP(JointConfig(max_train_frames=frames)).train(train)
        print(f"train CPU s {time.process_time() - t0:.1f}")
    print({k: v for k, v in model.report_.items() if k != "fit_frames"})
    artifacts.save(model, out)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
