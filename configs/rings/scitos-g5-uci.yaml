# The SCITOS G5 ring of the UCI "Wall-Following Robot Navigation Data" (sensor_readings_24.data):
# 24 ultrasound sensors every 15 degrees, columns US1..US24, readings in metres, a class label last.
#
# The dataset's documentation puts US1 at the front (180 deg) and US13 at the back, but the data do
# not agree: its own simplified distances are SD_front = min(US11..US15), SD_left = min(US18..US20),
# SD_right = min(US5..US9), i.e. US13 points ahead, US19 left and US7 right. So US_k sits at
# (k - 13) x 15 deg, counter-clockwise, and US1 at -180 deg. The robot followed the wall clockwise,
# with the wall on its LEFT: mirror it to make a right-wall follower's data.
count: 24
first_angle_deg: -180
direction: ccw
units: m
mirror: true
mapping: nearest
label_column: auto
