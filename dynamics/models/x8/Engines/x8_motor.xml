<?xml version="1.0"?>
<!-- The Skywalker X8's engine slot for avops: an electric engine of no shaft power driving JSBSim's
     direct thruster. It gives the model a throttle (which JSBSim's trim moves); the thrust itself is
     the published propulsion model, computed from that throttle in the aircraft file's
     external_reactions (see x8.xml). -->
<electric_engine name="x8_motor">
  <power unit="WATTS"> 0 </power>
</electric_engine>
