"""The 3D situational view and the sensor camera (viser), fed read-only from session snapshots."""
