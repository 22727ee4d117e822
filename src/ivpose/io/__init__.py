"""Reading and writing files: dataset and result folders, output checks."""
