"""Files the station writes and reads that are not scenes: images and tables."""
