import os

import torch

os.environ.setdefault("MUJOCO_GL", "egl")
torch.set_num_threads(1)  # (two test workers on two cores: more threads per worker only contend)
