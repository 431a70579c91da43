"""The views of a session: the Snapshot (the one state that is published, recorded and
replayed), who is looking (flags), and what each view makes of a snapshot — the GCS picture
(picture), the 3D scene (scene, camera). Pure: no I/O, no asyncio, no simulation objects."""
