"""Writers of genuine-format raw files (SCAND bags, RECON HDF5, GNM folders) for tests and synthetic data."""

from .gnm_folder import write_gnm_folder
from .images import encode_image
from .recon_hdf5 import write_recon_hdf5
from .scand_bag import RECORD_LATENCY_S, write_scand_bag

__all__ = ["RECORD_LATENCY_S", "encode_image", "write_gnm_folder", "write_recon_hdf5", "write_scand_bag"]
