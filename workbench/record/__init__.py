"""The control loop that runs a device on a task in the world, and recording its steps into
episode bags: demonstration collection and evaluation rollouts both run through it. Imports
`tasks`, `devices`, `data`, `sim` and `utils`.
"""
