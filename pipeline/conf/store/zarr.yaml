# Every run in one Zarr store inside the output folder
name: results.zarr
