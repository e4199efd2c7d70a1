"""Data in: scenes and their simulation, sensor profiles and noise, the Dataset type, file formats
(TUM, maps), the dataset readers (CARMEN logs, ROS bags, .npz; ``readers`` is their registry) and the
resolver (``sources.open_dataset``) that turns any dataset reference into a Dataset."""
