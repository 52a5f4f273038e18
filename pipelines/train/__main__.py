"""``python -m pipelines.train ...`` (and ``torchrun -m pipelines.train``): `nav2goal train`."""

from pipelines.train.cli import train_main

train_main()
