"""kinectd's processes: the command line now; the Zenoh service, workers and perception later."""
