"""Reading and writing files: datasets, results, frames folders, output checks, ROS bags and
camera calibration files in.

No computation and no scoring happen here.
"""
