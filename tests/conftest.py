import os
import sys

import pytest
import torch

sys.path.insert(0, os.path.dirname(__file__))  # tests/scenes.py


def pytest_collection_modifyitems(config, items):
    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs CUDA: on the GPU machine run tools/device_gpu_tests.sh (render) and tools/device_train_bench.sh (splat)")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)
