"""Foxglove views of a run: live (WebSocket) and recorded (MCAP), from one message builder (views.py)."""
