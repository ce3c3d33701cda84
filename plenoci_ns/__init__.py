"""plenoci-ns: plenoptic change detection and classification between two 3DGS captures (a nerfstudio plugin)."""

__version__ = "0.1.0"
