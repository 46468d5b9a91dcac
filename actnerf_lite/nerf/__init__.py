"""The NeRF stage (paper III, IV-A): volume rendering (eq. 1-2), the voxel fields, the dataset of
views in the object frame with its pose groups, the ensemble, its uncertainty (eq. 3-5) and the
metrics (PSNR per view, F-score)."""
