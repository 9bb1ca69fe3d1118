<!-- A cylinder of radius 3 cm and length 12 cm (150 g), standing; body frame at its centre. -->
<mujoco model="cylinder">
  <worldbody>
    <body name="object" pos="0 0 0.06">
      <freejoint name="object_joint"/>
      <geom name="cylinder" type="cylinder" size="0.03 0.06" mass="0.15" rgba="0.2 0.5 0.85 1"
            friction="1.0 0.005 0.0001"
            solref="0.004 1" condim="4" priority="1"/>
    </body>
  </worldbody>
</mujoco>
