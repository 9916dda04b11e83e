<?xml version="1.0"?>
<!-- The Aerosonde's engine slot for avops: an electric engine of no shaft power driving JSBSim's
     direct thruster. It gives the model a throttle (which JSBSim's trim moves); the thrust itself is
     the published motor and propeller model, computed from that throttle in the aircraft file's
     external_reactions (see aerosonde.xml). -->
<electric_engine name="aerosonde_motor">
  <power unit="WATTS"> 0 </power>
</electric_engine>
