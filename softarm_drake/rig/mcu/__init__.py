"""The valve MCU's side of the serial protocol: a reference program to flash on
the board (``main.py``, MicroPython; it also runs under CPython with pyserial,
which is how the tests run it), the board-specific part a lab edits
(``valve_board.py``) and the frame codec both sides share (``frames.py``).
See docs/rig.md, "Valve MCU"."""
