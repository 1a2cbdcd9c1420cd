"""Runs an exported actor in onnxruntime on the cases Recall acted on and checks the
actions agree within 1e-5.

Usage: python tests/check_onnx.py MODEL.onnx CASES.json   (prints "ok" and the largest
difference, or fails). CASES.json holds, each as {"shape": [...], "values": [flat]}, `obs`
[B, O], for a recurrent actor `hist_obs` [B, L, O], `hist_act` [B, L, A] and `hist_len`
[B], and Recall's `action` [B, A].
"""

import json
import sys

import numpy as np
import onnxruntime


def main(model: str, cases_path: str) -> None:
    cases = json.load(open(cases_path))
    session = onnxruntime.InferenceSession(model, providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    def array(name: str, dtype) -> np.ndarray:
        return np.asarray(cases[name]["values"], dtype=dtype).reshape(cases[name]["shape"])

    feeds = {name: array(name, np.int64 if name == "hist_len" else np.float32) for name in names}
    (action,) = session.run(["action"], feeds)
    expected = array("action", np.float32)
    assert action.shape == expected.shape, (action.shape, expected.shape)
    worst = float(np.max(np.abs(action - expected)))
    assert worst <= 1e-5, f"largest difference {worst:.3g} from Recall's actions"
    print(f"ok: {len(expected)} actions, inputs {names}, largest difference {worst:.3g}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
