import os
import sys

import pytest
import torch

sys.path.insert(0, os.path.dirname(__file__))  # tests/scenes.py


def pytest_collection_modifyitems(config, items):
    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs CUDA: run tools/device_gpu_tests.sh on the GPU machine")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)
