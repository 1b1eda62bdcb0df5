"""The operator's window: the teleop session (a state machine over takes), its pygame window and
the HUD drawn in it. Imports `record` and the wings below it, never `experiment`.
"""
