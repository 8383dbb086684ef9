/* Registration of the styles of this plugin with LAMMPS (plugin API v1/v2).
   LAMMPS auto-loads this library from LAMMPS_PLUGIN_PATH, which the lammps wheel
   fills from the "lammps.plugins" entry point of the pyworkflow package.
   SPHK_LAMMPS_VERSION is the version string of the wheel the plugin is built
   against (CMakeLists.txt reads it from the installed wheel). */

#include "lammpsplugin.h"

#include "fix_shear_forcing.h"
#include "pair_sph_korteweg.h"
#include "pair_sph_korteweg_omp.h"

using namespace LAMMPS_NS;

#ifndef SPHK_LAMMPS_VERSION
#error "SPHK_LAMMPS_VERSION (the LAMMPS version string of the wheel) must be defined by the build"
#endif

static Pair *pair_sph_korteweg_creator(LAMMPS *lmp)
{
  return new PairSPHKorteweg(lmp);
}

static Pair *pair_sph_korteweg_omp_creator(LAMMPS *lmp)
{
  return new PairSPHKortewegOMP(lmp);
}

static Fix *fix_shear_forcing_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixShearForcing(lmp, argc, argv);
}

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  lammpsplugin_t plugin;
  auto register_plugin = (lammpsplugin_regfunc) regfunc;

  plugin.version = SPHK_LAMMPS_VERSION;
  plugin.style = "pair";
  plugin.name = "sph/korteweg";
  plugin.info = "Korteweg SPH free-energy pair style with SDPD friction and noise";
  plugin.author = "pyworkflow developers";
  plugin.creator.v1 = (lammpsplugin_factory1 *) &pair_sph_korteweg_creator;
  plugin.handle = handle;
  (*register_plugin)(&plugin, lmp);

  plugin.name = "sph/korteweg/omp";
  plugin.info = "OpenMP variant of pair style sph/korteweg";
  plugin.creator.v1 = (lammpsplugin_factory1 *) &pair_sph_korteweg_omp_creator;
  (*register_plugin)(&plugin, lmp);

  plugin.style = "fix";
  plugin.name = "shear/forcing";
  plugin.info = "Shear-flow body force of the extra potential, eq. (17) of the seed";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_shear_forcing_creator;
  (*register_plugin)(&plugin, lmp);
}
