<!-- A mug from primitives: outer radius 4 cm, height 9 cm, 5 mm wall of 16 boxes, a
     bottom disc, and a handle of three capsules on the +x side (about 250 g). Body frame at
     the centre of the bottom face. Generated once by hand; edit freely. -->
<mujoco model="mug">
  <default>
    <default class="mug">
      <geom density="1100" rgba="0.92 0.9 0.82 1" friction="1.0 0.005 0.0001" solref="0.004 1" condim="4" priority="1"/>
    </default>
  </default>
  <worldbody>
    <body name="object">
      <freejoint name="object_joint"/>
      <geom name="mug_bottom" class="mug" type="cylinder" pos="0 0 0.003" size="0.040 0.003"/>
      <geom name="mug_wall00" class="mug" type="box" pos="0.03750 0.00000 0.0450" euler="0 0 0.00000" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall01" class="mug" type="box" pos="0.03465 0.01435 0.0450" euler="0 0 0.39270" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall02" class="mug" type="box" pos="0.02652 0.02652 0.0450" euler="0 0 0.78540" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall03" class="mug" type="box" pos="0.01435 0.03465 0.0450" euler="0 0 1.17810" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall04" class="mug" type="box" pos="0.00000 0.03750 0.0450" euler="0 0 1.57080" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall05" class="mug" type="box" pos="-0.01435 0.03465 0.0450" euler="0 0 1.96350" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall06" class="mug" type="box" pos="-0.02652 0.02652 0.0450" euler="0 0 2.35619" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall07" class="mug" type="box" pos="-0.03465 0.01435 0.0450" euler="0 0 2.74889" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall08" class="mug" type="box" pos="-0.03750 0.00000 0.0450" euler="0 0 3.14159" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall09" class="mug" type="box" pos="-0.03465 -0.01435 0.0450" euler="0 0 3.53429" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall10" class="mug" type="box" pos="-0.02652 -0.02652 0.0450" euler="0 0 3.92699" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall11" class="mug" type="box" pos="-0.01435 -0.03465 0.0450" euler="0 0 4.31969" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall12" class="mug" type="box" pos="-0.00000 -0.03750 0.0450" euler="0 0 4.71239" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall13" class="mug" type="box" pos="0.01435 -0.03465 0.0450" euler="0 0 5.10509" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall14" class="mug" type="box" pos="0.02652 -0.02652 0.0450" euler="0 0 5.49779" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_wall15" class="mug" type="box" pos="0.03465 -0.01435 0.0450" euler="0 0 5.89049" size="0.0025 0.00946 0.0450"/>
      <geom name="mug_handle_top" class="mug" type="capsule" fromto="0.038 0 0.072 0.062 0 0.066" size="0.005"/>
      <geom name="mug_handle_side" class="mug" type="capsule" fromto="0.062 0 0.066 0.062 0 0.026" size="0.005"/>
      <geom name="mug_handle_low" class="mug" type="capsule" fromto="0.062 0 0.026 0.038 0 0.02" size="0.005"/>
    </body>
  </worldbody>
</mujoco>
