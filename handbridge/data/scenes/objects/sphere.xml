<!-- A ball of radius 3.5 cm (120 g); body frame at its centre. -->
<mujoco model="sphere">
  <worldbody>
    <body name="object" pos="0 0 0.035">
      <freejoint name="object_joint"/>
      <geom name="sphere" type="sphere" size="0.035" mass="0.12" rgba="0.3 0.75 0.35 1"
            friction="1.0 0.005 0.0001"
            solref="0.004 1" condim="4" priority="1"/>
    </body>
  </worldbody>
</mujoco>
