"""Converters from SCAND (ROS1 bags), GoStanford / GNM folders and RECON (HDF5) to LeRobotDataset v3."""
