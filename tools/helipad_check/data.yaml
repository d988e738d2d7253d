# The learning-phase check of issue 18 on ../shared/data (beside the repository), split by video
# and scene, never by frame:
#   train: helipad-photos img_001-160 (octagonal H, one walk around a room) + helipad-frames video
#          20190926_125848 (the "H in a circle" sheet on a table)
#   val:   helipad-photos img_161-229 (the walk's last part, another corner of the room): the score
#          threshold is chosen here, never on the test frames
#   test:  helipad-frames video 20190926_125935 (the same sheet, another video) + the 13 pad-free
#          chessboard-left photos; `padpose train --evaluate` reports it. Two frames of the video,
#          20190926_125935_00000052 and _00000073, are left out: the sheet is in full view in both but
#          their label files are empty (a detector that finds it would score a false positive)
# The list entries are relative to this folder.
train: train.txt
val: val.txt
test: test.txt
names: [helipad]
