# Board entry point (runs at boot): the carmi sensor board over USB serial.
import board
import hal

b = board.Board(hal.Hal())
b.start()
while True:
    b.step()
