"""Pin extraction: camera frames of a TacTip to one 254-taxel vector per tap (sim or USB camera)."""
