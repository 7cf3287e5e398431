<?xml version="1.0"?>
<!-- Reconstructed from flightgear-protocols.md section 2.1 (the [RUN] carriagereturn bug output). -->
<PropertyList>
 <generic>
  <output>
   <var_separator>carriagereturn</var_separator>
   <line_separator>newline</line_separator>
   <chunk><name>i</name><node>/test/int</node><type>int</type><format>I%d</format></chunk>
   <chunk><name>f</name><node>/test/float</node><type>float</type><format>X%.3f</format></chunk>
   <chunk><name>s</name><node>/test/string</node><type>string</type><format>S%s</format></chunk>
   <chunk><name>t</name><node>/test/bool</node><type>bool</type></chunk>
  </output>
 </generic>
</PropertyList>
